"""A picklable recipe for a robot world, and the world it builds inside a worker process.

:class:`WorldSpec` holds, for the simulator, every texture and every randomizer, the
component's *factory reference* (``"module:attr"``) and its validated config instance,
resolved once from the registry in the parent process. A worker therefore needs no
registry (and no entry points: a test's in-memory registry works too) to build the world::

    spec = WorldSpec.from_scenario(ctx.scenario, ctx.registry)    # parent
    world = spec.world()                                          # worker (cached per process)
    world.use_texture("rug", 3)          # texture images are cached per (texture, seed)
    world.schedule.begin_episode(seed); world.sim.reset(seed) ...
"""

from __future__ import annotations

import hashlib
import os
import pickle
from collections import OrderedDict
from collections.abc import Sequence
from typing import Any

import attrs

from .config import structure_or_raise
from .errors import PluginError
from .interfaces import Randomizer, Simulator, Texture, TextureImage
from .randomization import RandomizationSchedule
from .registry import Registry, resolve
from .scenario_schema import ComponentSpec, Scenario


@attrs.frozen
class BuiltSpec:
    """A component ready to be built without a registry: ``factory(config)``."""

    kind: str
    name: str  # the registry name (set as ``obj.name``)
    label: str  # unique label within the world (textures: the name, suffixed when repeated)
    factory: Any  # "module:attr" string or an importable object
    config: Any
    has_config: bool = True

    def build(self) -> Any:
        fn = resolve(self.factory)
        obj = fn(self.config) if self.has_config else fn()
        try:
            obj.name = self.name
        except AttributeError:
            pass
        return obj


def resolve_spec(spec: ComponentSpec, registry: Registry, label: str | None = None) -> BuiltSpec:
    comp = registry.get(spec.kind, spec.plugin)
    cfg_cls = comp.config_class()
    config = spec.config
    if cfg_cls is not None and not isinstance(config, cfg_cls):
        config = structure_or_raise(config or {}, cfg_cls, what=f"{spec.kind} '{spec.plugin}' configuration")
    return BuiltSpec(spec.kind, spec.plugin, label or spec.plugin, comp.factory, config, cfg_cls is not None)


def texture_labels(specs: Sequence[ComponentSpec]) -> list[str]:
    """Unique names of a scenario's textures: the plugin name, ``name#2`` … when repeated."""
    seen: dict[str, int] = {}
    out = []
    for s in specs:
        k = seen.get(s.plugin, 0) + 1
        seen[s.plugin] = k
        out.append(s.plugin if k == 1 else f"{s.plugin}#{k}")
    return out


@attrs.frozen
class WorldSpec:
    simulator: BuiltSpec
    textures: tuple[BuiltSpec, ...] = ()
    randomizers: tuple[BuiltSpec, ...] = ()
    #: keep at most this many generated texture images per worker
    texture_cache: int = 24  # ≥ textures × texture seeds of a usual scenario (4 × 4 + held-out)

    @classmethod
    def from_scenario(cls, scenario: Scenario, registry: Registry, *, simulator: ComponentSpec | None = None,
                      textures: bool = True) -> WorldSpec:
        """Resolve the scenario's simulator (or ``simulator``), textures and randomizers
        (``textures=False``: a world on the plain ground, which never reads ``textures:``)."""
        sim = resolve_spec(simulator or scenario.simulator, registry)
        tex: tuple[BuiltSpec, ...] = ()
        if textures:
            labels = texture_labels(scenario.textures)
            tex = tuple(resolve_spec(s, registry, lab) for s, lab in zip(scenario.textures, labels, strict=True))
        rnd = tuple(resolve_spec(s, registry) for s in scenario.randomizers)
        return cls(sim, tex, rnd)

    @property
    def texture_names(self) -> list[str]:
        return [t.label for t in self.textures]

    def key(self) -> str:
        return hashlib.blake2b(pickle.dumps(self), digest_size=12).hexdigest()

    def with_texture_cache(self, folder: str) -> WorldSpec:
        """This spec with ``folder`` as the on-disk tile cache of every texture that has a
        ``cache_dir`` setting and none set (nor ``$EGOFRAME_TEXTURE_CACHE``). The cache
        holds exactly the generated pixels, so the world's output does not change; it
        lets worker processes share tiles instead of each generating its own."""
        if os.environ.get("EGOFRAME_TEXTURE_CACHE"):
            return self
        tex = []
        for t in self.textures:
            if attrs.has(type(t.config)) and hasattr(t.config, "cache_dir") and t.config.cache_dir is None:
                t = attrs.evolve(t, config=attrs.evolve(t.config, cache_dir=str(folder)))
            tex.append(t)
        return attrs.evolve(self, textures=tuple(tex))

    def build(self, *, randomize: bool = True) -> World:
        return World(self, randomize=randomize)

    def world(self, *, randomize: bool = True) -> World:
        """The world of this spec in this process (built once, then reused)."""
        k = (self.key(), randomize)
        w = _WORLDS.get(k)
        if w is None:
            while len(_WORLDS) >= 2:  # a worker rarely needs more than one world
                _, old = _WORLDS.popitem(last=False)
                old.close()
            w = _WORLDS[k] = World(self, randomize=randomize)
        else:
            _WORLDS.move_to_end(k)
        return w


_WORLDS: OrderedDict[tuple[str, bool], World] = OrderedDict()


class World:
    """The simulator, the texture objects and the randomization schedule of one process."""

    def __init__(self, spec: WorldSpec, *, randomize: bool = True):
        self.spec = spec
        self.sim: Simulator = spec.simulator.build()
        self.textures: dict[str, Texture] = {t.label: t.build() for t in spec.textures}
        self.randomizers: list[Randomizer] = [r.build() for r in spec.randomizers] if randomize else []
        self.schedule = RandomizationSchedule(self.sim, self.randomizers)
        self._images: OrderedDict[tuple[str, int], TextureImage] = OrderedDict()

    def texture_image(self, name: str, seed: int) -> TextureImage:
        key = (name, int(seed))
        img = self._images.get(key)
        if img is None:
            if name not in self.textures:
                raise KeyError(f"unknown texture '{name}'; this world has: {', '.join(self.textures) or '(none)'}")
            img = self.textures[name].generate(int(seed))
            self._check_image(name, int(seed), img)
            self._images[key] = img
            while len(self._images) > self.spec.texture_cache:
                self._images.popitem(last=False)
        else:
            self._images.move_to_end(key)
        return img

    def _check_image(self, name: str, seed: int, img: object) -> None:
        """A generated image must follow the Texture contract's image rules
        (:func:`egoframe.testing.texture.texture_image_problem`: uint8 (H, W) or (H, W, 3) pixels of
        at least 2×2 texels, a texel size in 10 µm … 10 cm); else a PluginError naming the texture,
        raised here rather than deep in the simulator that would render it."""
        from .testing.texture import texture_image_problem

        problem = texture_image_problem(img, gray=False)  # gray() is the contract's to check: a pass over the tile
        if problem is None:
            return
        spec = next((t for t in self.spec.textures if t.label == name), None)
        plugin = f"texture '{name}'" if spec is None or spec.name == name else f"texture '{name}' (plugin '{spec.name}')"
        factory = getattr(spec, "factory", None)
        if factory is not None and not isinstance(factory, str):
            factory = f"{getattr(factory, '__module__', '?')}:{getattr(factory, '__qualname__', type(factory).__name__)}"
        where = f" ({factory})" if factory else ""
        raise PluginError(f"{plugin}{where}: generate({seed}) returned an unusable image: {problem} "
                          "(egoframe.testing.check_texture runs these checks on a texture plugin)")

    def use_texture(self, name: str | None, seed: int = 0) -> None:
        """Ground image for the next reset (None: the simulator's plain ground)."""
        self.sim.set_texture(None if name is None else self.texture_image(name, seed))

    def close(self) -> None:
        self.sim.close()
