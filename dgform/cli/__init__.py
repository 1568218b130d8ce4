"""The ``dgform`` command line: ``main`` assembles the subcommands, one module per command group."""
