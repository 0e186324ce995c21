"""Difficulty cards of the registered tasks: how hard each is, measured the same way for all.

Per task (``tissuerl.list_tasks()``, or the names given), on held-out seeds no test or tuning
uses:

- **Initial error** over ``--init-targets`` episodes (median and quartiles, px²) and marker
  travel (each point's distance from its start to its target, median and 90th percentile).
- **Nonlinearity**: one-step prediction R² on held-out transitions (random 5 px moves, the
  exploration's) of a linear least-squares model and of the paper's MLP, fitted on the same
  training transitions. A linear model that predicts as well as the MLP means a Jacobian is
  all one needs.
- **Success within ``--actions`` actions** on ``--targets`` held-out episodes of:
  ``JacobianServo`` (model-free), LfD from ``--demos`` scripted demonstrations (the paper's
  Algorithm 2) and RL after its ``--budget`` (Algorithm 1, then its fixed model), both with
  the paper's simulation MPC (random shooting, N = 5,000, H = 5, step 5 / 2 / 1 px). Success
  is the env's own test (below ``success_px2``, plus the target's floor where targets may be
  unreachable).
- **Simulation speed**: control periods per second without pixels, and as a multiple of real
  time.

Each method meets each episode with the same seed, so tissue parameters, start and target
are the same for all three; episodes that start solved are skipped (they would count as a
success of every method). Run:

    python benchmarks/task_cards.py                  # every task, the paper's settings
    python benchmarks/task_cards.py large soft       # a subset
    python benchmarks/task_cards.py --quick          # a cheap smoke version (CI)
    python benchmarks/task_cards.py --docs docs      # also write docs/tasks.md's cards and pictures

It prints one card per task and writes ``task_cards.json`` into ``--out``.

A 3-D task seen by a stereo camera (``tissue3d``, ``tissue3d-lift``: positions in the camera
frame, millimetres) gets the same card in its own unit: errors in mm², travel in mm, the R²
on random moves of its exploration's size (its schedule's largest step, 1.5 mm), the three
methods with its own step schedule (1.5 / 0.6 / 0.3 mm), LfD from servo demonstrations on the
simulator (``tissuerl.bench.cells.demo_transitions``; no video demonstrator yet), and a
picture of both views side by side. Its success episodes start at seed 9,600
(:data:`EPISODE_SEED_3D`): seeds 9,500-9,509 (and the tests' 400-409) were used while tuning
the 3-D task's defaults, so they are not held out for it.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib
import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
sys.path.insert(0, str(Path(__file__).resolve().parent))

import numpy as np  # noqa: E402
import torch  # noqa: E402
from tensordict import TensorDict  # noqa: E402

import tissuerl  # noqa: E402
from tissuerl.bench import HELD_OUT_SEED as EPISODE_SEED  # noqa: E402
from tissuerl.bench import Cell, Method, run_cell  # noqa: E402
from tissuerl.bench.cells import episode_seeds as bench_episode_seeds  # noqa: E402
from tissuerl.envs import task_entry  # noqa: E402

#: First seed of the held-out episodes (targets, starts, tissue parameters). Tests and tuning
#: use other seeds (tests: below 5,000; tuning: 5,000-5,999).
HELD_OUT_SEED = 9000
# The success episodes start at EPISODE_SEED (9,500, tissuerl.bench's): a study's default
# targets, so a card and a study of the same method agree.

#: First success episode of a 3-D (camera-frame) task's card: 9,500-9,509 tuned its defaults.
EPISODE_SEED_3D = 9600


@dataclasses.dataclass(frozen=True)
class CardSettings:
    """How much each card measures; the defaults are the paper's settings.

    Args:
        targets: held-out episodes per method.
        init_targets: episodes for the initial-error statistics.
        actions: actions per episode before giving up.
        budget: RL exploration budget, actions (paper: 5,000).
        pretrain_steps: LfD pretraining steps.
        demos: scripted demonstrations for LfD (paper: 3).
        candidates: MPC candidates (paper's simulation: 5,000).
        horizon: MPC horizon (paper's simulation: 5).
        fit_transitions: training transitions of the R² fit (the test set is a quarter of it).
        fit_steps: Adam steps of the MLP fit.
        speed_steps: env steps timed for the speed figure.
        seed: seed of exploration, demonstrations, models and planners.
    """

    targets: int = 20
    init_targets: int = 100
    actions: int = 150
    budget: int = 5000
    pretrain_steps: int = 3000
    demos: int = 3
    candidates: int = 5000
    horizon: int = 5
    fit_transitions: int = 2000
    fit_steps: int = 3000
    speed_steps: int = 40
    seed: int = 0


QUICK = CardSettings(
    targets=2, init_targets=2, actions=8, budget=100, pretrain_steps=20, demos=1,
    candidates=200, horizon=3, fit_transitions=200, fit_steps=20, speed_steps=4,
)  # fmt: skip


def held_out(count: int, offset: int = 0) -> list[int]:
    return list(range(HELD_OUT_SEED + offset, HELD_OUT_SEED + offset + count))


def quartiles(x) -> list[float]:
    return [float(v) for v in np.percentile(np.asarray(x, dtype=np.float64), [25, 50, 75])]


def task_frame(name: str):
    """The frame of a task's positions (image pixels, or a stereo task's camera mm)."""
    from tissuerl.envs import TaskSpec

    return TaskSpec.of(task_entry(name).config).frame


def first_episode(name: str) -> int:
    """The first success episode's seed: the bench's held-out 9,500, or 9,600 on a 3-D task."""
    return EPISODE_SEED if task_frame(name).dim == 2 else EPISODE_SEED_3D


# -- initial error and marker travel ---------------------------------------------------------
def initial_errors(name: str, s: CardSettings) -> dict:
    """Keys in the task's unit ``u``: ``initial_error_{u}2_quartiles``, ``travel_{u}_median``,
    ``travel_{u}_p90``, ``floor_{u}2_quartiles``."""
    env = tissuerl.make(name, obs_source="state")
    f, u = env.frame, env.frame.unit
    errors, travel, floors = [], [], []
    for seed in held_out(s.init_targets):
        env.set_seed(seed)
        td = env.reset()
        errors.append(float(td[f.error_key]))
        travel += (td[f.target_key] - td[f.tissue_key]).norm(dim=-1).tolist()
        floors.append(float(env.target_floor_px2))
    env.close()
    return {
        f"initial_error_{u}2_quartiles": quartiles(errors),
        f"travel_{u}_median": float(np.median(travel)),
        f"travel_{u}_p90": float(np.percentile(travel, 90)),
        f"floor_{u}2_quartiles": quartiles(floors),
    }


# -- nonlinearity: linear vs MLP one-step R² -------------------------------------------------
def random_transitions(name: str, count: int, seed: int) -> TensorDict:
    """Transitions of random moves of the exploration's size (the paper's 5 px; a 3-D task's
    largest scheduled step), episodes of 100 actions, in the task's frame."""
    from tissuerl.data import to_transitions
    from tissuerl.training import EpsilonGreedy, MBRLConfig
    from tissuerl.training.builders import explore_step

    # the targets do not matter here: skip the per-point draws' floor searches
    draw = {"target_draw": "settled"} if hasattr(task_entry(name).config, "target_draw") else {}
    env = tissuerl.make(name, obs_source="state", batch_size=[5], seed=seed, **draw)
    f, step_size = env.frame, explore_step(env, MBRLConfig.explore_step_px)
    explore = EpsilonGreedy(
        env.num_arms, eps_start=1.0, eps_end=1.0, budget=1, step_px=step_size, seed=seed, frame=f
    )
    out, td, steps = [], env.reset(), 0
    while sum(len(t) for t in out) < count:
        td["action"] = explore.random_action(5).reshape(td[f.robot_key].shape)
        step = env.step(td)
        out.append(to_transitions(step, f))
        td = step["next"].exclude("reward", "done", "terminated", "truncated")
        steps += 1
        if steps % 100 == 0:
            td = env.reset()
    env.close()
    return torch.cat(out)[:count]


def nonlinearity(name: str, s: CardSettings) -> dict:
    from tissuerl.models import r2_score, velocity_targets
    from tissuerl.training import LfDConfig
    from tissuerl.training.experiments import pretrained_lfd

    f = task_frame(name)
    data = random_transitions(name, s.fit_transitions + s.fit_transitions // 4, s.seed)
    train, test = data[: s.fit_transitions], data[s.fit_transitions :]
    p, a = train[f.tissue_key].shape[-2], train[f.robot_key].shape[-2]

    def features(td):
        n = td.batch_size[0]
        parts = [td[f.tissue_key].reshape(n, -1), td[f.robot_key].reshape(n, -1)]
        return torch.cat([*parts, td["action"].reshape(n, -1), torch.ones(n, 1)], -1).double()

    coef = torch.linalg.lstsq(
        features(train), velocity_targets(train, f).reshape(len(train), -1).double()
    ).solution
    linear = r2_score(features(test) @ coef, velocity_targets(test, f).double())
    config = LfDConfig(pretrain_steps=s.fit_steps, seed=s.seed)
    learner = pretrained_lfd(train, p, a, config, frame=f)
    with torch.no_grad():
        pred = learner.model.velocity(test[f.tissue_key], test[f.robot_key], test["action"])
    mlp = r2_score(pred, velocity_targets(test, f))
    return {"r2_linear": float(linear), "r2_mlp": float(mlp)}


# -- success of the three methods -------------------------------------------------------------
def episode_seeds(name: str, s: CardSettings) -> list[int]:
    """The first ``s.targets`` held-out episodes that do not start solved (below the success
    threshold before any action, which would count as a success of every method)."""
    return bench_episode_seeds(name, first_episode(name), s.targets)


def method_card(name: str, s: CardSettings, method: Method, seeds: list[int]) -> dict:
    """One method's success on the card's episodes: a study cell (``tissuerl.bench``) run
    here, with the card's MPC settings."""
    method = dataclasses.replace(method, candidates=s.candidates, horizon=s.horizon)
    cell = Cell(name, "m", method, s.seed, s.targets, first_episode(name), s.actions, True)
    out = run_cell(cell)
    if out["status"] != "ok":
        raise RuntimeError(f"{name}: {out['error']}\n{out['traceback']}")
    ep = out["evaluations"]["m"]
    assert ep["target_seeds"] == seeds, (ep["target_seeds"], seeds)
    ok = [k for k in ep["success_action"] if k >= 0]
    u = ep.get("unit", "px")
    return {
        "success": len(ok) / len(seeds),
        "actions": ep["success_action"],
        f"final_error_{u}2": ep[f"final_error_{u}2"],
        f"floor_{u}2": ep[f"floor_{u}2"],
        "median_actions_of_successes": float(np.median(ok)) if ok else None,
        **out["learning"],
    }


def jacobian(name: str, s: CardSettings, seeds: list[int]) -> dict:
    return method_card(name, s, Method(mode="none", planner="jacobian"), seeds)


def lfd(name: str, s: CardSettings, seeds: list[int]) -> dict:
    method = Method(mode="lfd", demos=s.demos, pretrain_steps=s.pretrain_steps)
    return method_card(name, s, method, seeds)


def rl(name: str, s: CardSettings, seeds: list[int]) -> dict:
    return method_card(name, s, Method(mode="rl", budget=s.budget, explore_envs=5), seeds)


def speed(name: str, s: CardSettings) -> dict:
    from bench_env import time_steps

    env = tissuerl.make(name, obs_source="state", seed=0)
    step_s = float(np.median(time_steps(env, s.speed_steps)))
    env.close()
    period = env.task_spec.control_period
    return {"periods_per_s": 1.0 / step_s, "x_real_time": period / step_s}


# -- the card ---------------------------------------------------------------------------------
def card(name: str, s: CardSettings, picture: Path | None = None) -> dict:
    t0 = time.perf_counter()
    out = {"task": name, "description": task_entry(name).description}
    out["unit"] = task_frame(name).unit  # px, or mm on a 3-D task
    if picture is not None:
        draw_picture(name, picture)
    seeds = episode_seeds(name, s)
    out["episode_seeds"] = seeds
    for label, fn in (
        ("initial", lambda: initial_errors(name, s)),
        ("nonlinearity", lambda: nonlinearity(name, s)),
        ("speed", lambda: speed(name, s)),
        ("jacobian", lambda: jacobian(name, s, seeds)),
        ("lfd", lambda: lfd(name, s, seeds)),
        ("rl", lambda: rl(name, s, seeds)),
    ):
        t = time.perf_counter()
        out[label] = fn()
        out[label]["wall_s"] = time.perf_counter() - t
        print(f"  {name}: {label} done in {out[label]['wall_s']:.0f} s", file=sys.stderr)
    out["wall_s"] = time.perf_counter() - t0
    return out


def draw_picture(name: str, path: Path) -> None:
    """The task's camera at the first held-out episode's start, its target drawn on; a 3-D
    task's two views side by side (its targets, millimetres, projected into each view)."""
    import cv2

    from tissuerl.vision import draw_overlay

    stereo = task_frame(name).dim == 3
    env = tissuerl.make(name, obs_source="state", from_pixels=not stereo)
    env.set_seed(HELD_OUT_SEED)
    td = env.reset()
    if stereo:
        frame = np.concatenate([stereo_view(env, td, view, name) for view in ("left", "right")], 1)
    else:
        frame = draw_overlay(
            td["pixels"].numpy(),
            td["tissue_px"].numpy(),
            td["robot_px"].numpy(),
            td["target_px"].numpy(),
            text=name,
        )
    env.close()
    path.parent.mkdir(parents=True, exist_ok=True)
    small = cv2.resize(frame, None, fx=0.5, fy=0.5, interpolation=cv2.INTER_AREA)  # for docs
    cv2.imwrite(str(path), cv2.cvtColor(small, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_PNG_COMPRESSION, 9])


def stereo_view(env, td, view: str, name: str) -> np.ndarray:
    """One view of a 3-D task: markers and wrists at their pixels in it, the targets
    (millimetres, the left camera's frame) projected through the stereo calibration."""
    from tissuerl.vision import draw_overlay, project

    target = project(env.stereo_calibration(), td["target_mm"].double().numpy(), view)
    return draw_overlay(
        env.render(view=view),
        td[f"tissue_px_{view}"].numpy(),
        td[f"robot_px_{view}"].numpy(),
        np.asarray(target, dtype=np.float32),
        text=f"{name}: {view}",
    )


def print_card(c: dict) -> None:
    i, n, u = c["initial"], c["nonlinearity"], c.get("unit", "px")
    q = i[f"initial_error_{u}2_quartiles"]
    print(f"\n== {c['task']}: {c['description']}")
    if u != "px":
        print(f"(success episodes from seed {c['episode_seeds'][0]}: {c['episode_seeds']})")
    fmt = ".0f" if u == "px" else ".1f"  # mm² are a tenth of the size of px² here
    print(f"initial error {u}²   median {q[1]:{fmt}} (quartiles {q[0]:{fmt}}-{q[2]:{fmt}})")
    travel, p90 = i[f"travel_{u}_median"], i[f"travel_{u}_p90"]
    print(f"marker travel {u}    median {travel:.1f}, p90 {p90:.1f}")
    fq = i[f"floor_{u}2_quartiles"]
    if fq[2] > 0:
        print(f"target floor {u}²    median {fq[1]:.0f} (quartiles {fq[0]:.0f}-{fq[2]:.0f})")
    print(f"one-step R²         linear {n['r2_linear']:.3f}, MLP {n['r2_mlp']:.3f}")
    for label in ("jacobian", "lfd", "rl"):
        m = c[label]
        med = m["median_actions_of_successes"]
        actions = "-" if med is None else f"{med:.0f}"
        print(f"{label:<20}success {m['success']:.0%}, median actions {actions}")
    sp = c["speed"]
    rate, real = sp["periods_per_s"], sp["x_real_time"]
    print(f"speed               {rate:.0f} periods/s = {real:.1f}x real time")


def cards_table(cards: list[dict]) -> str:
    """The cards as a markdown table (what ``--docs`` writes into ``tasks.md``); one table
    per unit where tasks in pixels and in millimetres are carded together."""
    units = list(dict.fromkeys(c.get("unit", "px") for c in cards))
    if len(units) > 1:
        return "\n".join(cards_table([c for c in cards if c.get("unit", "px") == u]) for u in units)
    u = units[0] if units else "px"
    fmt = ".0f" if u == "px" else ".1f"
    head = (
        f"| task | initial error {u}² (median, quartiles) | travel {u} (median / p90) "
        f"| floor {u}² (median) | R² linear / MLP | Jacobian | LfD | RL | x real time |\n"
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- |\n"
    )
    rows = []
    for c in cards:
        i, n = c["initial"], c["nonlinearity"]
        q, f = i[f"initial_error_{u}2_quartiles"], i[f"floor_{u}2_quartiles"]

        def method(m: dict) -> str:
            med = m["median_actions_of_successes"]
            return f"{m['success']:.0%}" + ("" if med is None else f" ({med:.0f})")

        rows.append(
            f"| `{c['task']}` | {q[1]:{fmt}} ({q[0]:{fmt}}-{q[2]:{fmt}}) "
            f"| {i[f'travel_{u}_median']:{fmt}} / {i[f'travel_{u}_p90']:{fmt}} "
            f"| {f[1]:{fmt}} | {n['r2_linear']:.2f} / {n['r2_mlp']:.2f} "
            f"| {method(c['jacobian'])} | {method(c['lfd'])} | {method(c['rl'])} "
            f"| {c['speed']['x_real_time']:.0f} |"
        )
    return head + "\n".join(rows) + "\n"


def write_docs(docs: Path, cards: list[dict], s: CardSettings) -> None:
    """Replace the block between ``<!-- cards -->`` and ``<!-- /cards -->`` in ``tasks.md``."""
    path = docs / "tasks.md"
    text = path.read_text() if path.exists() else "<!-- cards -->\n<!-- /cards -->\n"
    start, end = "<!-- cards -->", "<!-- /cards -->"
    if start not in text or end not in text:
        raise SystemExit(f"{path} has no {start} ... {end} block to fill")
    settings = ", ".join(f"{k}={v}" for k, v in dataclasses.asdict(s).items())
    block = (
        f"{start}\n<!-- written by benchmarks/task_cards.py; settings: {settings} -->\n\n"
        f"{cards_table(cards)}{end}"
    )
    path.write_text(text[: text.index(start)] + block + text[text.index(end) + len(end) :])


def from_runs(sources: list[Path], names: list[str] | None, docs: Path | None) -> list[dict]:
    """The cards of earlier runs (e.g. two halves of the suite run side by side), in task
    order; all runs must share their settings."""
    runs = [json.loads(Path(src).read_text()) for src in sources]
    settings = {json.dumps(r["settings"], sort_keys=True) for r in runs}
    if len(settings) != 1:
        raise SystemExit(f"the runs in {sources} used different settings: {settings}")
    by_task = {c["task"]: c for r in runs for c in r["cards"]}
    order = names or sorted(by_task, key=lambda n: (n != "paper", n))
    cards = [by_task[n] for n in order]
    for c in cards:
        print_card(c)
    print("\n" + cards_table(cards))
    if docs is not None:
        write_docs(docs, cards, CardSettings(**runs[0]["settings"]))
    return cards


def main(argv: list[str] | None = None) -> list[dict]:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("tasks", nargs="*", help="task names (default: every registered task)")
    p.add_argument("--quick", action="store_true", help="a cheap smoke version (CI)")
    p.add_argument("--out", type=Path, default=Path("runs/task_cards"))
    p.add_argument(
        "--docs", type=Path, default=None,
        help="write the cards into DOCS/tasks.md and the pictures under DOCS/images/tasks",
    )  # fmt: skip
    p.add_argument(
        "--from", dest="sources", type=Path, nargs="+", default=None,
        help="print (and --docs) the cards of earlier runs' task_cards.json instead of measuring",
    )  # fmt: skip
    p.add_argument(
        "--import", dest="modules", action="append", default=[], metavar="MODULE",
        help="import MODULE first (it may register tasks of its own)",
    )  # fmt: skip
    for f in dataclasses.fields(CardSettings):
        p.add_argument(f"--{f.name.replace('_', '-')}", type=int, default=None)
    args = p.parse_args(argv)
    for module in args.modules:
        try:
            importlib.import_module(module)
        except ImportError as exc:
            p.error(f"--import {module}: {exc}")
    s = QUICK if args.quick else CardSettings()
    given = {f.name: getattr(args, f.name) for f in dataclasses.fields(CardSettings)}
    s = dataclasses.replace(s, **{k: v for k, v in given.items() if v is not None})
    names = args.tasks or tissuerl.list_tasks()
    unknown = sorted(set(names) - set(tissuerl.list_tasks()))
    if unknown:
        p.error(f"unknown tasks {unknown}; choose from {tissuerl.list_tasks()}")
    if args.sources is not None:
        return from_runs(args.sources, names if args.tasks else None, args.docs)
    torch.set_num_threads(1)
    args.out.mkdir(parents=True, exist_ok=True)
    cards = []
    for name in names:
        picture = None if args.docs is None else args.docs / "images" / "tasks" / f"{name}.png"
        cards.append(card(name, s, picture))
        print_card(cards[-1])
        result = {"settings": dataclasses.asdict(s), "cards": cards}
        (args.out / "task_cards.json").write_text(json.dumps(result, indent=1))
    print("\n" + cards_table(cards))
    if args.docs is not None:
        write_docs(args.docs, cards, s)
    return cards


if __name__ == "__main__":
    main()
