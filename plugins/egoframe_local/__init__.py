"""The ``local`` executor: a spawn-context process pool on this machine."""
