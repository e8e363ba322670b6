"""A person as the expert: the session and its log, the terminal, the replay, the web page."""
