"""Assembly: the runner, the rig builders, the force source, recordings, systemd glue."""
