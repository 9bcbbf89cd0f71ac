"""The ``titan`` command line: one module per subcommand under ``subcommands/``."""
