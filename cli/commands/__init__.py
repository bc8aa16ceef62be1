"""The sub-commands of ``pacp``: each module has ``add_arguments(parser)`` and ``run(args)``."""
