"""What a study is: a grid of tasks x methods x seeds, each cell evaluated on held-out targets.

A :class:`Method` is a planner, how its model is learnt (``mode``) and the options of both;
named presets (``"jacobian"``, ``"lfd"``, ``"rl"``, ...) are registered in :data:`METHODS`, and a
command line or config file names a preset with options changed (:func:`parse_method`,
:meth:`Study.from_toml`). A :class:`Cell` is one task, one method and one seed: one learning run
plus its evaluations. Pure data: nothing here imports Ray, MuJoCo or torch.
"""

from __future__ import annotations

import dataclasses
import json
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from tissuerl.registry import Registry

__all__ = [
    "DEMO_MAPS",
    "HELD_OUT_SEED",
    "METHODS",
    "Cell",
    "Method",
    "Study",
    "StudyConfigError",
    "UnknownMethodError",
    "list_methods",
    "parse_method",
    "register_method",
]

#: First seed of the held-out episodes a study evaluates on (targets, starts, tissue
#: parameters). Tests use seeds below 5,000, tuning 5,000-5,999; the task cards' success
#: episodes are these same ones (``benchmarks/task_cards.py``).
HELD_OUT_SEED = 9500

#: Modes whose ``Method.snapshots`` give one evaluation each (a learning run's stages).
SNAPSHOT_MODES = ("rl", "sac")

#: ``Method`` options of the MPC, which mode ``"sac"`` (a policy acts) refuses to change.
MPC_OPTIONS = (
    "planner", "candidates", "horizon", "steps", "members", "risk", "explore_risk", "occlusion",
)  # fmt: skip

#: How LfD may use demonstrations recorded by another camera (``Method.demo_map``).
DEMO_MAPS = ("none", "homography")


class UnknownMethodError(KeyError):
    """No method preset of that name is registered."""


class StudyConfigError(ValueError):
    """A study's grid or a method's options are not valid."""


@dataclass(frozen=True)
class Method:
    """One way to control a task: a planner, how its model is learnt, and their options.

    The defaults are the paper's simulation settings (MPC N = 5,000, H = 5, variable step;
    RL budget 5,000 actions; LfD from 3 demonstrations, 3,000 pretraining steps).

    Args:
        mode: how the controller is made (a mode of :data:`tissuerl.bench.MODES`): ``"none"``
            (no model: the planner must be model-free, e.g. ``"jacobian"``), ``"lfd"``
            (pretrain on scripted demonstrations of the task, learn online per target: the
            paper's Algorithm 2), ``"rl"`` (explore, then plan with the fixed model: Algorithm
            1), ``"sac"`` (model-free: train SAC for the budget, then act with its policy,
            :mod:`tissuerl.bench.sac`; the MPC options do not apply and must be left at
            their defaults), ``"idle"`` (does nothing: measures the runner's own overhead).
        planner: a registered planner name (``tissuerl.planners.list_planners()``).
        candidates: MPC candidates N.
        horizon: MPC horizon H.
        steps: the step rules evaluated, each ``"variable"`` (the paper's 5 / 2 / 1 px
            schedule), ``"robot"`` (8 / 4 px) or a fixed step in pixels; more than one gives
            one evaluation each.
        budget: RL exploration actions (SAC: training actions).
        explore_envs: tissues explored side by side (RL, SAC).
        snapshots: fractions of the RL budget whose model is evaluated (SAC: whose policy),
            one evaluation each.
        demos: scripted demonstrations (LfD), recorded in the cell.
        demo_path: a demonstration file or directory (``*.mkv``, ``*.bag``) to learn from
            instead of scripted ones (LfD); on a cluster, a path every node can read.
        pretrain_steps: LfD pretraining steps on the demonstrations.
        online: the model keeps learning while it controls, one update per action, each
            episode from a copy of what the learning run left (model, optimiser, buffers);
            ``None``: the mode's own way (LfD learns online, the paper's Algorithm 2; RL
            plans with its fixed model, Algorithm 1), ``True`` / ``False`` choose.
        members: world-model members (an ensemble when > 1); 0: the planner's own (5 for
            the planners over an ensemble's members, ``"pets"``, else 1).
        risk: weight of the members' disagreement in the planner's cost (``"pets"``).
        explore_risk: RL explores with the method's planner at this risk (< 0: seek the
            members' disagreement) instead of the paper's random shooting over the mean.
        demo_map: how LfD uses demonstrations recorded by another camera than the task's:
            ``"none"`` (as recorded, the paper's) or ``"homography"`` (mapped into the
            task's images by the homography of the tissue plane between the demonstrations'
            view of the tissue at rest (their sidecar's) and the task's first view:
            :func:`tissuerl.demos.demo_homography`).

    Examples:
        >>> Method(mode="rl", planner="cem", budget=1000).planner
        'cem'
    """

    mode: str = "rl"
    planner: str = "random"
    candidates: int = 5000
    horizon: int = 5
    steps: tuple[str | float, ...] = ("variable",)
    budget: int = 5000
    explore_envs: int = 5
    snapshots: tuple[float, ...] = (1.0,)
    demos: int = 3
    demo_path: str | None = None
    pretrain_steps: int = 3000
    online: bool | None = None
    members: int = 0
    risk: float = 0.0
    explore_risk: float = 0.0
    demo_map: str = "none"
    occlusion: float = 0.0

    def __post_init__(self) -> None:
        for name in ("steps", "snapshots"):  # lists from JSON or TOML, or one value
            value = getattr(self, name)
            value = tuple(value) if isinstance(value, list | tuple) else (value,)
            object.__setattr__(self, name, value)
        if not self.steps or not self.snapshots:
            raise StudyConfigError("steps and snapshots need at least one entry each")
        for step in self.steps:
            if step not in ("variable", "robot") and not (
                isinstance(step, int | float) and step > 0
            ):
                raise StudyConfigError(f"a step is 'variable', 'robot' or pixels > 0, got {step!r}")
        if self.online not in (None, True, False):
            raise StudyConfigError(f"online is true, false or unset, got {self.online!r}")
        if self.demo_map not in DEMO_MAPS:
            raise StudyConfigError(f"demo_map is one of {DEMO_MAPS}, got {self.demo_map!r}")
        if self.mode == "sac":  # a policy acts: options of the MPC would be silently ignored
            defaults = {f.name: f.default for f in dataclasses.fields(Method)}
            defaults["steps"] = ("variable",)
            # the policy does not learn while it is evaluated either
            changed = [n for n in (*MPC_OPTIONS, "online") if getattr(self, n) != defaults[n]]
            if changed:
                raise StudyConfigError(
                    f"mode 'sac' acts with its own policy: {', '.join(changed)} do not apply; "
                    "leave them at their defaults"
                )
        if not all(0.0 < f <= 1.0 for f in self.snapshots):
            raise StudyConfigError(f"snapshots are fractions in (0, 1], got {self.snapshots}")
        positive = ("candidates", "horizon", "budget", "explore_envs", "demos")
        bad = [n for n in positive if getattr(self, n) < 1]
        if bad or self.pretrain_steps < 0 or self.members < 0 or self.occlusion < 0:
            raise StudyConfigError(
                f"need {', '.join(positive)} >= 1 and pretrain_steps, occlusion, members >= 0"
            )

    def to_dict(self) -> dict:
        """The options as plain data (lists, not tuples: what JSON gives back)."""
        out = dataclasses.asdict(self)
        out["steps"], out["snapshots"] = list(self.steps), list(self.snapshots)
        return out

    def evaluations(self) -> list[tuple[str, float, str | float]]:
        """``(suffix, snapshot fraction, step)`` of each evaluation; the suffix is empty where
        the method has one evaluation."""
        snaps = self.snapshots if self.mode in SNAPSHOT_MODES else (1.0,)
        out = []
        for frac in snaps:
            for step in self.steps:
                parts = [f"{round(frac * 100)} %"] if len(snaps) > 1 else []
                if len(self.steps) > 1:
                    parts.append(f"step {step:g}" if isinstance(step, int | float) else step)
                out.append((" " + ", ".join(parts) if parts else "", frac, step))
        return out


METHODS: Registry[Method] = Registry("method", UnknownMethodError, "tissuerl.bench.register_method")


def register_method(name: str, method: Method, *, overwrite: bool = False) -> Method:
    """Register a method preset, usable by name on the command line and in config files."""
    return METHODS.add(name, method, overwrite=overwrite)


def list_methods() -> list[str]:
    """The registered method presets, sorted."""
    return METHODS.names()


register_method("jacobian", Method(mode="none", planner="jacobian"))
register_method("lfd", Method(mode="lfd"))
register_method("rl", Method(mode="rl"))
register_method("lfd-cem", Method(mode="lfd", planner="cem"))
register_method("rl-cem", Method(mode="rl", planner="cem"))
register_method("lfd-pets", Method(mode="lfd", planner="pets"))
register_method("rl-pets", Method(mode="rl", planner="pets"))
register_method("sac", Method(mode="sac", budget=20_000))
register_method("idle", Method(mode="idle"))


def _value(text: str) -> Any:
    """A command-line option value: a number, true/false, a ``;``-separated list, or text."""
    if ";" in text:
        return [_value(t) for t in text.split(";") if t]
    try:
        return json.loads(text)
    except json.JSONDecodeError:
        return text


def _method(options: dict[str, Any], base: Method | None = None) -> Method:
    names = {f.name for f in dataclasses.fields(Method)}
    unknown = sorted(set(options) - names)
    if unknown:
        raise StudyConfigError(f"unknown method options {unknown}; choose from {sorted(names)}")
    return Method(**options) if base is None else dataclasses.replace(base, **options)


def method_from(preset: str, options: dict[str, Any]) -> Method:
    """The preset ``preset`` with ``options`` replaced; unknown options raise."""
    return _method(options, METHODS.get(preset))


def parse_method(spec: str) -> tuple[str, Method]:
    """``[LABEL=]PRESET[:KEY=VALUE,...]`` -> ``(label, method)``.

    The label defaults to the spec itself. Lists are ``;``-separated.

    Examples:
        >>> label, m = parse_method("rl:planner=cem,budget=1000")
        >>> label, m.planner, m.budget
        ('rl:planner=cem,budget=1000', 'cem', 1000)
        >>> parse_method("fig7=rl:steps=5;2;variable")[1].steps
        (5, 2, 'variable')
    """
    label = spec
    head, eq, rest = spec.partition("=")
    if eq and ":" not in head:
        label, spec = head, rest
    preset, _, opts = spec.partition(":")
    options = {}
    for item in filter(None, opts.split(",")):
        key, eq, value = item.partition("=")
        if not eq:
            raise StudyConfigError(f"method option {item!r} in {spec!r} is not KEY=VALUE")
        options[key.strip().replace("-", "_")] = _value(value.strip())
    return label, method_from(preset.strip(), options)


@dataclass(frozen=True)
class Cell:
    """One task, one method, one seed: one learning run plus its evaluations.

    Attributes:
        seed: seed of the learning run (exploration, demonstrations, model, planners).
        target_seed, targets: the evaluations run the first ``targets`` episodes from seed
            ``target_seed`` on that do not start solved (the same for every method and seed).
        actions: most actions per evaluation episode.
        stop_on_success: end an episode below the threshold (else run on for the steady state).
    """

    task: str
    label: str
    method: Method
    seed: int
    targets: int
    target_seed: int
    actions: int
    stop_on_success: bool

    @property
    def key(self) -> str:
        """A file-safe name, unique within a study."""
        safe = re.sub(r"[^A-Za-z0-9_.-]+", "-", f"{self.task}__{self.label}")
        return f"{safe}__seed{self.seed}"

    def spec(self) -> dict:
        """Everything that determines the cell's results, as plain data."""
        return dataclasses.asdict(self) | {"method": self.method.to_dict()}


@dataclass(frozen=True)
class Study:
    """The grid: every task x method x seed is a :class:`Cell`.

    Args:
        tasks: registered task names (``tissuerl.list_tasks()``).
        methods: ``{label: Method}``.
        seeds: learning-run seeds.
        targets: held-out episodes each cell evaluates on.
        target_seed: first seed of those episodes (default: :data:`HELD_OUT_SEED`).
        actions: most actions per episode (paper: 150).
        stop_on_success: end episodes below the success threshold (``False`` runs every
            episode for ``actions`` actions, for steady-state errors and the paper's Fig. 7).

    Examples:
        >>> s = Study(tasks=("paper",), methods={"jacobian": METHODS.get("jacobian")}, seeds=(0, 1))
        >>> [c.key for c in s.cells()]
        ['paper__jacobian__seed0', 'paper__jacobian__seed1']
    """

    tasks: tuple[str, ...]
    methods: dict[str, Method]
    seeds: tuple[int, ...] = (0,)
    targets: int = 20
    target_seed: int = HELD_OUT_SEED
    actions: int = 150
    stop_on_success: bool = True
    name: str = field(default="study", compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "tasks", tuple(self.tasks))
        object.__setattr__(self, "seeds", tuple(int(s) for s in self.seeds))
        if not self.tasks or not self.methods or not self.seeds:
            raise StudyConfigError("a study needs at least one task, one method and one seed")
        if self.targets < 1 or self.actions < 1:
            raise StudyConfigError("targets and actions must be >= 1")
        for what, items in (("tasks", self.tasks), ("seeds", self.seeds)):
            if len(set(items)) != len(items):
                raise StudyConfigError(f"{what} repeat: {items}")
        keys = [c.key for c in self.cells()]
        if len(set(keys)) != len(keys):  # labels that differ only in characters a file drops
            raise StudyConfigError(f"method labels {list(self.methods)} give clashing file names")

    def cells(self) -> list[Cell]:
        """Every cell, task-major."""
        return [
            Cell(
                task,
                label,
                method,
                seed,
                self.targets,
                self.target_seed,
                self.actions,
                self.stop_on_success,
            )  # fmt: skip
            for task in self.tasks
            for label, method in self.methods.items()
            for seed in self.seeds
        ]

    def to_dict(self) -> dict:
        out = dataclasses.asdict(self)
        out["methods"] = {label: m.to_dict() for label, m in self.methods.items()}
        out["tasks"], out["seeds"] = list(self.tasks), list(self.seeds)
        return out

    @classmethod
    def from_dict(cls, data: dict) -> Study:
        """A study from plain data: ``to_dict``'s, or a config file's (see :meth:`from_toml`)."""
        data = dict(data)
        methods = {}
        for label, opts in (data.pop("methods", None) or {}).items():
            opts = dict(opts)
            preset = opts.pop("preset", label if label in METHODS else None)
            # no preset: a full definition, from Method's defaults
            methods[label] = method_from(preset, opts) if preset else _method(opts)
        fields = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - fields)
        if unknown:
            raise StudyConfigError(
                f"unknown study settings {unknown}; choose from {sorted(fields)}"
            )
        if "tasks" not in data:
            raise StudyConfigError('a study needs its tasks (tasks = ["paper", ...])')
        return cls(methods=methods, **data)

    @classmethod
    def from_toml(cls, path: str | Path) -> Study:
        """A study from a TOML file, e.g.::

        tasks = ["paper", "surface"]
        seeds = [0, 1, 2]
        targets = 20
        [methods]
        jacobian = {}                              # a preset, by its name
        rl-cem = { preset = "rl", planner = "cem", budget = 2000 }
        """
        path = Path(path)
        try:
            data = tomllib.loads(path.read_text())
        except tomllib.TOMLDecodeError as exc:
            raise StudyConfigError(f"{path}: {exc}") from None
        data.setdefault("name", path.stem)
        return cls.from_dict(data)
