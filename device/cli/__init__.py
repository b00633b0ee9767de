"""The `facear` commands. Nothing imports this layer."""
