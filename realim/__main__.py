"""`python -m realim` runs the command line."""

from realim.cli import main

main()
