"""``python -m easnet_search <command>``: the same as the ``easnet`` console script."""

from easnet_search.cli import main

if __name__ == "__main__":
    raise SystemExit(main())
