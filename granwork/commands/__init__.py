"""One module per ``granwork`` subcommand: each has ``add_parser(subparsers)`` and ``run(args)``."""
