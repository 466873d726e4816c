"""A plugin whose import ends the process, for the tests."""
