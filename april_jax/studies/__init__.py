"""What ``april reproduce`` runs: the paper's studies, their tidy results, tables and figures."""
