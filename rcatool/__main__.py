"""``python -m rcatool`` runs the command-line interface."""

from rcatool.cli import main

if __name__ == "__main__":  # pragma: no cover
    main()
