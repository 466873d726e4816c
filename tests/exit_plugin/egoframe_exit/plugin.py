"""Ends the importing process at once (no exception, no cleanup): ``os._exit(3)``."""

import os

print("egoframe_exit: about to os._exit(3)")  # must not garble anyone's output
os._exit(3)
