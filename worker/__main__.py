"""``python -m worker``: a worker configured from the environment (``worker.main.main``)."""

from worker.main import main

main()
