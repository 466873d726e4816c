"""Registration only: light imports, so `egoframe plugins` stays fast."""

import egoframe


@egoframe.hookimpl
def egoframe_api_version():
    return 1


@egoframe.hookimpl
def egoframe_register(registrar):
    registrar.add(
        "texture",
        "stripes",
        "egoframe_stripes.components:StripesTexture",
        config="egoframe_stripes.components:StripesConfig",
        description="Parallel stripes of random widths and gray levels.",
    )
    registrar.add(
        "task",
        "stand_still",
        "egoframe_stripes.components:StandStillTask",
        config="egoframe_stripes.components:StandStillConfig",
        description="Reward staying in place: -(|dx| + |dy|) - 0.1 |dyaw|.",
    )
