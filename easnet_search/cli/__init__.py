"""Command-line interface: ``easnet <command>`` and ``easnet-search``.

``core`` holds the registry, the parser and the exit codes; ``options`` the shared options; one module per
group of commands registers them when imported: ``model`` (info, export, eval, predict), ``train``,
``latency`` (profile, latency, profile-resize), ``onboard``, ``search`` (easnet-search, front), ``accuracy``
(accuracy-dataset, accuracy-predictor), ``serve``.
"""

from easnet_search.cli import accuracy, latency, model, onboard, search, serve, train  # noqa: F401  (they register their commands)
from easnet_search.cli.core import COMMANDS, EXIT_FAILURE, EXIT_OK, EXIT_USAGE, Command, CommandError, main, register
from easnet_search.cli.search import search_main

__all__ = [
    "COMMANDS",
    "EXIT_FAILURE",
    "EXIT_OK",
    "EXIT_USAGE",
    "Command",
    "CommandError",
    "main",
    "register",
    "search_main",
]
