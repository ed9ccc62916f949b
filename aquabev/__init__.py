"""The operator side: the `aquabev` CLI, the launcher/supervisor and profile loading."""
