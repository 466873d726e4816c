"""A broken plugin for the tests."""
