"""What the modules of ``flexmas-train`` share: its name and its configuration error."""

#: The command's name (in its messages).
PROG = "flexmas-train"


class ConfigError(ValueError):
    """A bad configuration key or value; the message is one line naming it."""
