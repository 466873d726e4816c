"""Never finishes importing: every command that imported it in-process would stall."""

import time

import egoframe


@egoframe.hookimpl
def egoframe_register(registrar):  # never reached
    registrar.add("texture", "never", "egoframe_hang.plugin:nothing")


while True:
    time.sleep(3600)
