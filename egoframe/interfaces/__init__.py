"""The interfaces every component implements. One module per interface:

========================  =====================================================
:mod:`.simulator`         :class:`Simulator`: physics, robot, sensors
:mod:`.texture`           :class:`Texture` and :class:`TextureImage`: ground images
:mod:`.randomizer`        :class:`Randomizer` and :class:`WorldKnobs`
:mod:`.gait`              :class:`GaitGenerator`
:mod:`.selfmodel`         :class:`SelfModel`
:mod:`.planner`           :class:`Planner`
:mod:`.task`              :class:`Task`
:mod:`.executor`          :class:`Executor`
========================  =====================================================

Every interface maps to a registry *kind* of the same lower-case name (``self_model`` for
:class:`SelfModel`), see :data:`KINDS`.
"""

from .executor import Executor, Job
from .gait import GaitGenerator, GaitResult
from .planner import Planner, ScoreFn
from .randomizer import Moment, Randomizer, WorldKnobs
from .selfmodel import FitReport, SelfModel
from .simulator import Simulator
from .task import Task, TaskState
from .texture import Material, Texture, TextureImage

#: Registry kind name → interface class.
KINDS: dict[str, type] = {
    "simulator": Simulator,
    "texture": Texture,
    "randomizer": Randomizer,
    "gait": GaitGenerator,
    "self_model": SelfModel,
    "planner": Planner,
    "task": Task,
    "executor": Executor,
}

__all__ = [
    "KINDS",
    "Executor",
    "FitReport",
    "GaitGenerator",
    "GaitResult",
    "Job",
    "Moment",
    "Planner",
    "Randomizer",
    "ScoreFn",
    "SelfModel",
    "Simulator",
    "Task",
    "TaskState",
    "Texture",
    "TextureImage",
    "Material",
    "WorldKnobs",
]
