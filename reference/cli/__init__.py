"""Subcommands of ``stereofx`` owned by ``reference``: one module each, with
``add_arguments(parser)`` and ``run(args)`` (see :mod:`stereofx.cli`)."""
