"""A plugin whose import hangs, for the tests."""
