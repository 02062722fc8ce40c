"""Per-suite planners: BDDL goal predicates -> a list of skills (see `expert.py`)."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from vvlaps.policies.experts.articulated import OpenDrawer, PushDrawer, drawer_drop_point
from vvlaps.policies.experts.basic import Settle
from vvlaps.policies.experts.door import CloseDoor
from vvlaps.policies.experts.drawer_drag import DragDrawer, LevelDrag, clear_of_drawer
from vvlaps.policies.experts.geometry import site_half_extents
from vvlaps.policies.experts.grasps import BoxGrasp, MugGrasp, RimGrasp
from vvlaps.policies.experts.handle_geometry import StagingPoint
from vvlaps.policies.experts.handle_insert import SlideIn
from vvlaps.policies.experts.knob import TurnKnob
from vvlaps.policies.experts.motion import TILT
from vvlaps.policies.experts.pick_place import PickPlace, PickPlaceParams
from vvlaps.policies.experts.push import Push
from vvlaps.sim.suites import TaskSpec
from vvlaps.sim.types import Scene

Skill = Callable[[Scene, int], "np.ndarray | None"]


def table_params(**overrides) -> PickPlaceParams:
    """PickPlace geometry for the table-top suites (table at z≈0.9, or ≈0.44 in the living room): the carry
    height follows the obstacles instead of libero_object's absolute 0.30 m, and objects are placed by their body
    origin because that is what LIBERO's On/In predicates test."""
    base = dict(
        carry_clearance=0.05,
        place_ref="origin",
        retreat=0.06,
        release_on_stall=True,
        place_clearance=0.02,
        place_tol=0.008,
        release_tol=0.012,
        integral=True,
        still=0.006,
        damping=0.5,
        tilt=TILT,
        wrist=True,
        align=True,
    )
    base.update(overrides)
    return PickPlaceParams(**base)


def is_bowl(name: str) -> bool:
    return "bowl" in name


def grasp_for(name: str):
    if is_bowl(name):
        return RimGrasp()
    if "mug" in name:
        return MugGrasp()
    if "frypan" in name:
        # By the handle, 2.5 cm wide: the pan is 20 cm across. LIBERO's chefmate_8_frypan has its handle along its
        # local +x (local box x -0.097..0.259, the pan's rim 5.8 cm high): 3/4 along it, 1.4 cm under its top.
        return BoxGrasp(along="y", shift=(0.064, 0.0), top_depth=0.014)
    return BoxGrasp()


def is_under(region: str) -> bool:
    """A region under a board (a shelf's lower compartment): an object goes in sideways, not from above."""
    return "shelf" in region and region.endswith("_bottom_region")


def nearest_in(region: str, obj: str, margin: float = 0.025) -> Callable[[Scene], tuple[np.ndarray, float]]:
    """The place target (xy, bottom z) nearest the object's origin inside ``region``'s box, ``margin`` in from its
    sides: the least way to slide (the box's centre would put a pan's far rim against the shelf's back)."""

    def target(scene: Scene) -> tuple[np.ndarray, float]:
        c, half = scene.sites[region].pos, site_half_extents(scene, region)
        lo, hi = c[:2] - half[:2] + margin, c[:2] + half[:2] - margin
        return np.clip(scene.objects[obj].pos[:2], lo, hi), float(c[2] - half[2])

    return target


def pick_place(
    obj: str,
    target: str,
    relation: str = "on",
    target_fn: Callable[[Scene], tuple[np.ndarray, float]] | None = None,
    **overrides,
) -> PickPlace:
    """A table-top `PickPlace` with the grasp for ``obj``; ``overrides`` change `table_params`."""
    return PickPlace(
        obj=obj,
        target=target,
        params=table_params(**overrides),
        grasp=grasp_for(obj),
        target_fn=target_fn,
        relation=relation,
    )


def plan_spatial(task: TaskSpec) -> list[Skill]:
    """libero_spatial: every task is (On akita_black_bowl_1 plate_1), from ten different starts."""
    return [Settle(), *(pick_place(p[1], p[2]) for p in task.problem.goal if p[0] == "on")]


LEVELS = ("top", "middle", "bottom")


def drawer_joint(region: str) -> tuple[str, str]:
    """(fixture, joint) of a cabinet region such as ``wooden_cabinet_1_middle_region`` (LIBERO names the slide
    joint of each level ``<fixture>_<level>_level``)."""
    for level in LEVELS:
        suffix = f"_{level}_region"
        if region.endswith(suffix):
            fixture = region[: -len(suffix)]
            return fixture, f"{fixture}_{level}_level"
    raise ValueError(f"{region} is not a drawer region")


def door_joint(fixture: str) -> str:
    """LIBERO's microwave calls its door hinge ``<fixture>_microjoint``."""
    return f"{fixture}_microjoint"


def is_drawer_region(name: str) -> bool:
    return "cabinet" in name and any(name.endswith(f"_{lv}_region") for lv in LEVELS)


def is_pushed(pred: tuple[str, ...]) -> bool:
    """(On <plate> <region>): a 13.7 cm plate is too wide for the fingers, so it is pushed ("push the plate to
    the front of the stove")."""
    return pred[0] == "on" and "plate" in pred[1] and pred[2].endswith("_region")


def skills_for(
    pred: tuple[str, ...], place_offset: tuple[float, float] = (0.0, 0.0), drag_top: bool = False
) -> list[Skill]:
    """The skills that make one BDDL goal predicate true (``place_offset``: see `PickPlaceParams`; ``drag_top``:
    put things into a top drawer by `drag_into_top_drawer`)."""
    kind = pred[0]
    if kind == "open" and is_drawer_region(pred[1]) and pred[1].endswith("_bottom_region"):
        # no grasp of the bar fits under the middle drawer's (libero_90 task 6): dragged by the level hand
        return [LevelDrag(joint=drawer_joint(pred[1])[1], goal_q=-0.15)]
    if kind == "open" and is_drawer_region(pred[1]):
        fixture, joint = drawer_joint(pred[1])
        return [OpenDrawer(joint=joint, fixture=fixture, goal_q=-0.15)]
    if kind == "close" and is_drawer_region(pred[1]):
        fixture, joint = drawer_joint(pred[1])
        return [PushDrawer(joint=joint, fixture=fixture, goal_q=0.0003)]  # LIBERO: shut once q > 0
    if kind == "close":  # a hinged door (the microwave)
        return [CloseDoor(joint=door_joint(pred[1]))]
    if kind == "turnon":
        return [TurnKnob(joint=f"{pred[1]}_button", fixture=pred[1], goal_q=0.75)]
    if kind == "in" and is_drawer_region(pred[2]) and drag_top and pred[2].endswith("_top_region"):
        return drag_into_top_drawer(pred[1], pred[2], place_offset)
    if kind == "in" and is_drawer_region(pred[2]):
        # Open it only ~13 cm: fully open, the drawer's slab hangs over the bowl next to the cabinet and leaves the
        # 21 cm hand no way down to its rim (measured: ≤ 2 mm of room at q = -0.15, 7-15 mm at -0.13 to -0.12).
        fixture, joint = drawer_joint(pred[2])
        open_it = OpenDrawer(joint=joint, fixture=fixture, goal_q=-0.13, only_if_closed=True)
        return [open_it, drawer_place(pred[1], pred[2], joint, place_offset)]
    if kind == "in" and "microwave" in pred[2] and "mug" in pred[1]:  # in through the side, by the handle
        obj, region, fixture = pred[1], pred[2], fixture_of(pred[2])
        door = door_joint(fixture)
        # Open less than 80°, the door's free edge stands beside the way in with no room for the hand: 8 of the 8
        # failures in 50 resets (76-79°). Then it is pushed open to 95° first, from the inside of the panel.
        widen = CloseDoor(joint=door, goal_q=-1.65, direction=-1.0, unless=-1.4)
        stage = pick_place(obj, region, target_fn=StagingPoint(obj, fixture, door, region))
        return [widen, stage, SlideIn(obj=obj, region=region, door=door, fixture=fixture)]
    if is_pushed(pred):
        return [Push(obj=pred[1], target=pred[2], max_retries=6)]
    if kind == "in" and is_under(pred[2]):  # dragged in along the table (libero_90 task 42: 0/8 -> 14/16)
        return [pick_place(pred[1], pred[2], "in", nearest_in(pred[2], pred[1]), slide_lift=0.0)]
    if kind in ("on", "in"):
        return [pick_place(pred[1], pred[2], kind, place_offset=place_offset)]
    raise ValueError(f"no skill for {pred}")


def drawer_place(obj: str, region: str, joint: str, place_offset: tuple[float, float]) -> PickPlace:
    """Pick ``obj`` and let it down into the open drawer of ``region`` (`drawer_drop_point`)."""

    def drop_point(scene: Scene) -> tuple[np.ndarray, float]:
        return drawer_drop_point(scene, region, joint, obj)

    def front_edge(scene: Scene) -> np.ndarray:
        out = scene.joint_axes[joint]
        return np.array([-out[1], out[0], 0.0])

    place = pick_place(
        obj, region, "in", drop_point, release_on_stall=False, place_clearance=0.006, place_offset=place_offset
    )
    if not (is_bowl(obj) or "mug" in obj):  # a rim grasp is radial: any side of a round object will do
        place.closing_along = front_edge
    return place


def drag_into_top_drawer(obj: str, region: str, place_offset: tuple[float, float]) -> list[Skill]:
    """``obj`` into a top drawer: pushed out from under where the open drawer will stand (if it stands there),
    the drawer dragged open by its bar's top (`DragDrawer`), then picked and placed as `skills_for` does.
    libero_goal task 3 (the bowl beside the wooden cabinet): 24/50 with the grasp-and-pull and no push
    (`results/experts/`); the numbers with this plan are in `docs/design.md`."""
    _, joint = drawer_joint(region)
    goal_q = -0.13  # as the grasp version: fully open, the slab hangs over the bowl
    # Fingertips 2.2 cm up the bowl's wall (seeded resets 0-30): 3 cm up tipped it or sent it sideways, and the rim
    # grasp then met the slab or the bowl (4 of 20); 1.5 cm up the hand came down on the rim and shoved it.
    clear = Push(obj=obj, goal_fn=clear_of_drawer(joint, obj, goal_q), height=0.022, max_retries=2)
    drag = DragDrawer(joint=joint, goal_q=goal_q, only_if_closed=True)
    return [clear, drag, drawer_place(obj, region, joint, place_offset)]


def plan_goal(task: TaskSpec) -> list[Skill]:
    """libero_goal: one scene, ten goals; each predicate maps to a skill. Its wooden cabinet's top drawer is
    dragged open (`drag_into_top_drawer`); libero_10's and libero_90's drawers keep the handle grasp, which is
    what their tables were measured with, but for opening a bottom drawer (`LevelDrag`, in `skills_for`)."""
    skills: list[Skill] = [Settle()]
    for pred in task.problem.goal:
        skills.extend(skills_for(pred, drag_top=True))
    return skills


def fixture_of(region: str) -> str:
    """The fixture a region site belongs to: ``wooden_cabinet_1_top_region`` -> ``wooden_cabinet_1``."""
    parts = region.split("_")
    for i in range(len(parts) - 1, 0, -1):
        if parts[i].isdigit():
            return "_".join(parts[: i + 1])
    return region


def step_order(pred: tuple[str, ...], goal: tuple[tuple[str, ...], ...]) -> int:
    """Turning the stove on comes first (a pot on the burner would sit next to the knob). Closing comes last when
    an object goes into that fixture (the drawer or door must stay open for it), else first: an open drawer hangs
    over what stands next to its cabinet (libero_90 task 1: the bowl to go on top, under the open top drawer)."""
    if pred[0] == "turnon":
        return 0
    if pred[0] == "close":
        shut = fixture_of(pred[1])
        fills = any(p[0] == "in" and fixture_of(p[2]) == shut for p in goal)
        return 3 if fills else 1
    return 2


def plan_10(task: TaskSpec) -> list[Skill]:
    """libero_10 (and libero_90): one to three predicates per task, in `step_order`."""
    goal = tuple(task.problem.goal)
    preds = sorted(goal, key=lambda p: step_order(p, goal))
    offsets = shared_site_offsets(preds)
    skills: list[Skill] = [Settle()]
    for i, pred in enumerate(preds):
        skills.extend(skills_for(pred, offsets.get(i, (0.0, 0.0))))
    return skills


def shared_site_offsets(preds: list[tuple[str, ...]]) -> dict[int, tuple[float, float]]:
    """Two objects picked onto one site (both moka pots on the burner): side by side along x, 4.5 cm apart,
    not on the same spot. Index in ``preds`` -> place offset."""
    picked = [
        i
        for i, p in enumerate(preds)
        if p[0] in ("on", "in") and not is_pushed(p) and p[2].endswith("_region") and "basket" not in p[2]
    ]
    offsets = {}
    for i in picked:
        same = [j for j in picked if preds[j][2] == preds[i][2]]
        if len(same) > 1:
            k, n = same.index(i), len(same)
            offsets[i] = (0.045 * (2 * k - (n - 1)), 0.0)
    return offsets


__all__ = ["plan_10", "plan_goal", "plan_spatial", "skills_for"]
