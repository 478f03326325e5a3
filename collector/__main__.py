"""``python -m collector`` runs the ``dronet-collect`` command."""

from collector.cli import main

main()
