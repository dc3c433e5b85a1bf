"""The subcommands of ``latency-lab``: one module per subcommand, named for it.

Each module has ``add_arguments(parser)``, which gives the subcommand's parser its
description, its arguments and the function that runs it; :mod:`latency_lab.cli` lists them
(with their one-line help), imports only the one being run, and maps errors to exit codes.
A subcommand may print with another's helper (``demo`` ends with ``analyze``'s group table).
"""
