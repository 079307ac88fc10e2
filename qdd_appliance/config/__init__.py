"""The configuration: the app config, its layering, the TOML reader and the link settings.

No zenoh and no MAVLink dialect: the plant's child process imports this."""
