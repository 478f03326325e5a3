"""``python -m dronet_collect`` runs the ``dronet-collect`` command."""

from dronet_collect.cli import main

main()
