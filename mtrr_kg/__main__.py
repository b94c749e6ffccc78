"""``python -m mtrr_kg`` is the ``mtrr`` command."""

from mtrr_kg.cli import main

if __name__ == "__main__":
    main()
