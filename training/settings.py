"""What the modules of ``flexmas-train`` share."""

#: The command's name (in its messages).
PROG = "flexmas-train"
