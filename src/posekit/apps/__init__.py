"""The application layer: one typed job per ``posekit`` command.

Each module here holds the job a command runs: a frozen settings dataclass in (what
``config.yml`` holds and ``--config`` / ``--set`` change), a typed summary out, and the run's
results folder written on the way.  The CLI only parses arguments into these objects and prints
the summary; the batch runners and sweeps call the same jobs.  Layer order (checked by
``tests/unit/test_architecture.py``): ``errors util config results`` → ``geometry`` → ``types`` → ``io``
→ algorithms → ``apps`` → ``batch`` → ``cli``.
"""
