"""One module a subcommand; each defines register(subparsers) and sets func on its parser."""
