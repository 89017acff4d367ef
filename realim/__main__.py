"""`python -m realim` runs the command line."""

from realim.cli import main

if __name__ == "__main__":  # not when a spawned worker process (a Dask cluster's) imports this module again
    main()
