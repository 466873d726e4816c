"""Claims the texture name 'stripes', which the example plugin registers too."""

import egoframe


@egoframe.hookimpl
def egoframe_register(registrar):
    registrar.add("texture", "stripes", "egoframe_broken.dupe:nothing", description="a duplicate claim")
