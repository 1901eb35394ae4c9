"""One module per `searchlight` subcommand: ``configure(parser)`` and ``run(args) -> int``."""
