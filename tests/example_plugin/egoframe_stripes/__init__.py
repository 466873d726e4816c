"""An example third-party egoframe plugin (see CONTRIBUTING.md)."""
