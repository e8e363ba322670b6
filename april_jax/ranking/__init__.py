"""Learning from the expert's answers: the archive of ranked demonstrations, the
RankSVM, the criteria that choose what to show (AEUS, EUBO, Thompson), the Bayesian
posterior and the version space of Fig. 1."""
