"""`python -m fpend` runs the command line."""

from .cli import main

main()
