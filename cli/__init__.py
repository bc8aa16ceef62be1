"""pacp_cli: the ``pacp`` command, above the four packages it drives.

``pacp_codec`` (the codec) is the lowest package; ``pacp_training``,
``pacp_eval`` and ``pacp_optimizer`` build on it; this package parses the
command line and calls them. Nothing below imports it.
"""
