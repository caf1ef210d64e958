"""Component roles, their interfaces, status flags and the plugin registry."""
