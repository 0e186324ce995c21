"""The built-in tasks: the paper's tissue and harder ones, each a frozen configuration.

Each task is a :class:`~tissuerl.envs.TissueConfig` registered by name (``tissuerl.make``,
``examples/mbrl_raven.py --task NAME``). Where a value is not the paper's, its comment says
where it comes from. What each task's difficulty measures out to (initial errors,
nonlinearity, what the Jacobian baseline and the learned methods reach, speed) is on its card:
``python benchmarks/task_cards.py``, shown with a picture of each in ``docs/tasks.md``.

Scale, for reading the values: the paper's top camera at 0.3 m sees 3,480 px per metre of
sheet, so its 45 px wrist half-square is 13 mm; the 16 x 12 cm sheet's lattice cells are
13 x 10 mm; a node carries 2.1 g.
"""

from __future__ import annotations

import dataclasses

from tissuerl.envs.registry import register_task
from tissuerl.envs.scene import SceneConfig
from tissuerl.envs.stereo_env import StereoTissueEnv
from tissuerl.envs.task import TissueConfig
from tissuerl.envs.task3d import Tissue3DConfig

__all__ = [
    "CAMERA",
    "HETEROGENEOUS",
    "LARGE",
    "OCCLUSION",
    "PAPER",
    "STIFFENING",
    "SURFACE",
    "TISSUE3D",
    "TISSUE3D_LIFT",
    "UNREACHABLE",
    "VISCOELASTIC",
    "register_builtin_tasks",
]

#: The paper's simulated tissue, exactly as it has always been.
PAPER = TissueConfig()

#: Large motions: a close-up camera at 20 cm (a laparoscope's working distance is 5-15 cm,
#: the paper's camera is at 30 cm: 5,220 px/m) and wrists travelling up to 19 mm from rest
#: (1.5x the paper's 13 mm): 100 px half-squares, 4.9x the paper's area in the image. The
#: planar lattice folds where real tissue would wrinkle out of plane once grasps travel more
#: than about two cells, so two-cell springs (2x the lattice's) hold it flat; the grip is
#: twice as stiff so the held patch follows the jaws (the paper's grip lets it lag).
LARGE = TissueConfig(
    workspace_half_px=100.0,
    scene=SceneConfig(camera_height_m=0.2, bend_stiffness_factor=2.0, grip_stiffness=200.0),
)

#: Strain-stiffening tissue: soft tissue's stress-strain curve is close to exponential (Fung's
#: quasi-linear viscoelasticity; collagen fibres straighten and bear load one after another),
#: stiffening several-fold over 10-20 % strain (skin, liver capsule, mesentery). A soft base
#: (4 N/m) with two recruited fibre families, 3x at 5 % and 9x at 12 % strain, over wrists
#: travelling 20 mm (70 px half-squares), so the image Jacobian changes across the workspace.
STIFFENING = TissueConfig(
    workspace_half_px=70.0,
    scene=SceneConfig(
        stiffness=4.0, stiffening=((0.05, 2.0), (0.12, 6.0)), bend_stiffness_factor=1.0
    ),
)

#: Tissue resting on an organ or table: Coulomb friction mu m g per node with mu ~ 0.2 for
#: wet tissue on tissue (about 4 mN on a 2.1 g node), so small moves move nothing until the
#: springs overcome static friction (stick-slip) and where the sheet settles depends on the
#: path to it. Wrists travel 26 mm (90 px half-squares) so targets lie beyond the dead zone.
SURFACE = TissueConfig(
    workspace_half_px=90.0,
    scene=SceneConfig(friction_n=0.004, bend_stiffness_factor=1.0),
)

#: Viscoelastic tissue: soft tissue creeps, its stress relaxing over seconds (Fung,
#: "Biomechanics", 1993; liver and brain relaxation time constants of about 0.1-10 s). A
#: viscous drag of 5 N s/m per node (50x the paper's) makes the sheet follow a move with a
#: time constant of about 2 s, so most of a move's effect arrives in later control periods;
#: targets are where the sheet settles 5 s after a placement (10 periods).
VISCOELASTIC = TissueConfig(target_settle_periods=10, scene=SceneConfig(damping=5.0))

#: Heterogeneous tissue, new each episode: a stiff inclusion (a tumour, 5x stiffer, radius
#: 19 mm) at a random place, lattice stiffness 6-12 N/m (inter-patient variation of
#: soft-tissue moduli is about 2x) and damping 0.1-20 N s/m (from the paper's quick tissue
#: to creep four times slower than the viscoelastic task's, relaxation time constants of
#: up to about 7 s) drawn per episode, and grasp points shifted by up to a cell: a method
#: must adapt online. The inclusion's 60 N/m springs need a 2.5 ms step.
HETEROGENEOUS = TissueConfig(
    inclusion_radius_frac=0.12,
    inclusion_stiffness_factor=5.0,
    stiffness_range=(6.0, 12.0),
    damping_range=(0.1, 20.0),
    grasp_jitter_nodes=1,
    target_settle_periods=10,
    scene=SceneConfig(timestep=0.0025, bend_stiffness_factor=1.0),
)

#: The paper's tissue with the paper's kind of targets: each point's target is where it
#: settles for a wrist placement of its own, so two arms cannot always reach all four together
#: ("it is not always feasible to place the four tissue points at exactly their desired
#: positions using only two robot arms"); success is judged against each target's floor.
UNREACHABLE = dataclasses.replace(PAPER, target_draw="per_point")

#: The full workspace with the instruments in view: each wrist's 8 mm shaft drawn as seen from
#: above, wrists free over 26 mm (90 px half-squares) so they pass over the markers, two of
#: which sit beside the instruments' paths. Observed through vision by default: the tracker's
#: ``tissue_found`` / ``tracking_ok`` show what the camera lost.
OCCLUSION = TissueConfig(
    workspace_half_px=90.0,
    scene=SceneConfig(
        instrument_shafts=True,
        bend_stiffness_factor=1.0,
        tissue_uv=((2 / 12, 5 / 12), (10 / 12, 9 / 12), (6 / 12, 5 / 12), (6 / 12, 10 / 12)),
    ),
)

#: The paper's tissue seen by a camera at another pose than the default demonstrations'
#: (recorded on "paper"): turned 25 degrees about its optical axis, moved 10 mm and 6 mm in
#: the sheet's plane and zoomed 13 % (26 -> 23 degrees field of view).
CAMERA = dataclasses.replace(
    PAPER,
    scene=SceneConfig(camera_yaw_deg=25.0, camera_xy_m=(0.01, -0.006), fovy_deg=23.0),
)


#: A 3-D sheet under gravity on a support, seen by a stereo camera: wrists lift, lower and
#: slide (boxes 20 x 20 mm, 12 mm up and 3 mm down), positions in millimetres.
TISSUE3D = Tissue3DConfig()

#: The 3-D sheet with targets that need lifting: each target's wrists were raised 6-12 mm off
#: the support, so markers near the grasps must come off it (the flap's marker less so).
TISSUE3D_LIFT = Tissue3DConfig(target_lift_mm=(6.0, 12.0))


def register_builtin_tasks() -> None:
    """Register the built-in tasks (done once, when ``tissuerl.envs`` is imported)."""
    tasks = [
        ("paper", PAPER, "the paper's simulated tissue: 13 x 13 lattice, 90 px wrist squares"),
        ("large", LARGE, "large motions: close-up camera, wrists travelling 1.5x further"),
        ("stiffening", STIFFENING, "strain-stiffening tissue: the Jacobian changes as it pulls"),
        ("surface", SURFACE, "tissue on a surface with dry friction: stick-slip, history"),
        ("viscoelastic", VISCOELASTIC, "creeping tissue: a move's effect arrives over seconds"),
        ("heterogeneous", HETEROGENEOUS, "a random stiff inclusion, stiffness, damping, grasps"),
        ("unreachable", UNREACHABLE, "targets drawn per point, judged against their floor"),
        ("occlusion", OCCLUSION, "full workspace, instrument shafts hide markers, vision"),
        ("camera", CAMERA, "the paper's tissue from another camera pose than the demos'"),
    ]
    for name, config, description in tasks:
        register_task(
            name,
            config=config,
            description=description,
            env_kwargs={"obs_source": "vision"} if name == "occlusion" else None,
            demo_task="paper" if name == "camera" else None,
        )
    stereo = [
        ("tissue3d", TISSUE3D, "3-D sheet on a support, stereo camera, mm: lift, lower, slide"),
        ("tissue3d-lift", TISSUE3D_LIFT, "the 3-D sheet with targets that need lifting"),
    ]
    for name, config, description in stereo:
        # Gaussian CEM: LfD from three demonstrations reached 18 of 20 tuning targets with it,
        # 12 with the paper's random shooting (seven axis moves) over the same model.
        register_task(
            name,
            config=config,
            env=StereoTissueEnv,
            description=description,
            planner="gaussian-cem",
        )
