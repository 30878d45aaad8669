"""hide_registry."""
