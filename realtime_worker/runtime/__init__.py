"""The worker process at run time: serving, the run loop, its supervisor, recorder and results."""
