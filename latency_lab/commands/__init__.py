"""The subcommands of ``latency-lab``: one module per subcommand, named for it.

Each module holds its subcommand's arguments and the job it runs; :mod:`latency_lab.cli`
builds the parser from them and maps their errors to exit codes.
"""
