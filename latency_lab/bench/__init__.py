"""The benchmark rows of ``latency-lab bench``, one module per part of the platform measured.

Each function here takes ``quick`` and ``repeat`` and returns rows (flat dicts);
:mod:`latency_lab.commands.bench` names them, runs them and prints or writes the rows.
"""
