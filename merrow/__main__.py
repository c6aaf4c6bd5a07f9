"""``python -m merrow`` runs the command line."""

from merrow.cli import main

main()
