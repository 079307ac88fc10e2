"""The command line: ``qdd`` (main), ``qdd bench`` (bench), the link commands (link)."""
