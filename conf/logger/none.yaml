# No loggers (tests, debugging).
