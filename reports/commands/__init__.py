"""One thin module per subcommand: ``add_parser(parser)`` and ``run(args)``."""
