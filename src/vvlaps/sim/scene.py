"""Privileged scene readout for scripted experts: object and region poses, world AABBs, fixture joints."""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from vvlaps.sim.types import Boxes, Pose, Scene


@dataclass(frozen=True)
class _Index:
    """Name ↔ id tables, built once per env (model ids never change: we never recompile)."""

    bodies: dict[str, int]
    sites: dict[str, int]
    geoms: dict[str, np.ndarray]  # object name -> its colliding geom ids
    geom_owner: dict[int, str]
    joints: dict[str, int]  # articulated fixture joints (hinge / slide outside the robot)
    joint_geoms: dict[str, np.ndarray]  # joint name -> colliding geoms of the bodies it moves
    left_finger: frozenset[int]
    robot_base: int  # body id of the robot's root body
    right_finger: frozenset[int]


def _subtree_bodies(model: mujoco.MjModel, root: int) -> list[int]:
    return [b for b in range(model.nbody) if _is_descendant(model, b, root)]


def _is_descendant(model: mujoco.MjModel, body: int, root: int) -> bool:
    while body > 0:
        if body == root:
            return True
        body = int(model.body_parentid[body])
    return root == 0


def _build_index(env) -> _Index:
    model = env.sim.model._model
    names = list(env.objects_dict) + list(env.fixtures_dict)
    bodies = {n: int(env.obj_body_id[n]) for n in names if n in env.obj_body_id}
    for n in names:  # fixtures are not always in obj_body_id
        if n not in bodies:
            root = env.get_object(n).root_body
            bodies[n] = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, root)
    geoms, owner = {}, {}
    for n, b in bodies.items():
        sub = set(_subtree_bodies(model, b))
        # A geom collides when either of its bitmasks is set: the microwave's geoms have contype 0 and
        # conaffinity 1 (no other LIBERO object in the four suites has such geoms).
        ids = [g for g in range(model.ngeom) if model.geom_bodyid[g] in sub and _collides(model, g)]
        geoms[n] = np.array(ids, dtype=np.int64)
        owner.update({g: n for g in ids})
    sites = {}
    for n in env.object_sites_dict:
        sid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, n)
        if sid >= 0:
            sites[n] = sid
    robot_joints = set(env.robots[0].robot_joints) | set(env.robots[0].gripper.joints)
    joints = {}
    for j in range(model.njnt):
        name = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_JOINT, j)
        # int(): `np.int32 in (mjtJoint, ...)` is False although `==` holds, which left this table empty.
        kind = int(model.jnt_type[j])
        if (
            name
            and name not in robot_joints
            and kind in (int(mujoco.mjtJoint.mjJNT_HINGE), int(mujoco.mjtJoint.mjJNT_SLIDE))
        ):
            joints[name] = j
    joint_geoms = {}
    for name, j in joints.items():
        sub = set(_subtree_bodies(model, int(model.jnt_bodyid[j])))
        ids = [g for g in range(model.ngeom) if model.geom_bodyid[g] in sub and _collides(model, g)]
        joint_geoms[name] = np.array(ids, dtype=np.int64)
    grip = env.robots[0].gripper.important_geoms

    def ids(keys: tuple[str, ...]) -> frozenset[int]:
        out = set()
        for k in keys:
            out |= {mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, g) for g in grip[k]}
        return frozenset(out)

    return _Index(
        bodies=bodies,
        sites=sites,
        geoms=geoms,
        geom_owner=owner,
        joints=joints,
        joint_geoms=joint_geoms,
        robot_base=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, env.robots[0].robot_model.root_body),
        left_finger=ids(("left_finger", "left_fingerpad")),
        right_finger=ids(("right_finger", "right_fingerpad")),
    )


def _collides(model: mujoco.MjModel, g: int) -> bool:
    return bool(model.geom_contype[g] or model.geom_conaffinity[g])


def _geom_boxes(model: mujoco.MjModel, data: mujoco.MjData, geom_ids: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """World centres and world half-extents, float64[n, 3] each, of the given geoms' boxes."""
    centers = model.geom_aabb[geom_ids, :3]
    halves = model.geom_aabb[geom_ids, 3:]
    mats = data.geom_xmat[geom_ids].reshape(-1, 3, 3)
    world_c = data.geom_xpos[geom_ids] + np.einsum("nij,nj->ni", mats, centers)
    return world_c, np.einsum("nij,nj->ni", np.abs(mats), halves)


def _local_aabb(model: mujoco.MjModel, data: mujoco.MjData, geom_ids: np.ndarray, body: int) -> np.ndarray:
    """float64[2, 3]: the box around the given geoms in the frame of ``body``."""
    if len(geom_ids) == 0:
        return np.zeros((2, 3))
    rb, pb = data.xmat[body].reshape(3, 3), data.xpos[body]
    rel = np.einsum("ji,njk->nik", rb, data.geom_xmat[geom_ids].reshape(-1, 3, 3))  # R_b^T R_g
    c = (data.geom_xpos[geom_ids] - pb) @ rb + np.einsum("nij,nj->ni", rel, model.geom_aabb[geom_ids, :3])
    h = np.einsum("nij,nj->ni", np.abs(rel), model.geom_aabb[geom_ids, 3:])
    return np.stack([(c - h).min(0), (c + h).max(0)])


def _world_aabb(model: mujoco.MjModel, data: mujoco.MjData, geom_ids: np.ndarray) -> np.ndarray:
    """float64[2, 3]: the world-frame axis-aligned box around the given geoms."""
    if len(geom_ids) == 0:
        return np.zeros((2, 3))
    centers = model.geom_aabb[geom_ids, :3]
    halves = model.geom_aabb[geom_ids, 3:]
    mats = data.geom_xmat[geom_ids].reshape(-1, 3, 3)
    world_c = data.geom_xpos[geom_ids] + np.einsum("nij,nj->ni", mats, centers)
    world_h = np.einsum("nij,nj->ni", np.abs(mats), halves)
    return np.stack([(world_c - world_h).min(0), (world_c + world_h).max(0)])


def read_scene(env) -> Scene:
    index = env.__dict__.get("_vvlaps_scene_index")
    if index is None:
        index = _build_index(env)
        env._vvlaps_scene_index = index
    model, data = env.sim.model._model, env.sim.data._data
    objects = {n: Pose(data.xpos[b].copy(), data.xquat[b].copy()) for n, b in index.bodies.items()}
    sites = {}
    for n, s in index.sites.items():
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, data.site_xmat[s])
        sites[n] = Pose(data.site_xpos[s].copy(), quat)
    touching_left, touching_right = set(), set()
    pairs = set()
    for c in data.contact[: data.ncon]:
        o1, o2 = index.geom_owner.get(int(c.geom1)), index.geom_owner.get(int(c.geom2))
        if o1 is not None and o2 is not None and o1 != o2:
            pairs.add((min(o1, o2), max(o1, o2)))
        for a, b in ((c.geom1, c.geom2), (c.geom2, c.geom1)):
            owner = index.geom_owner.get(int(b))
            if owner is None:
                continue
            if a in index.left_finger:
                touching_left.add(owner)
            elif a in index.right_finger:
                touching_right.add(owner)
    robot = env.robots[0]
    return Scene(
        objects=objects,
        sites=sites,
        site_sizes={n: model.site_size[s].copy() for n, s in index.sites.items()},
        joints={n: float(data.qpos[model.jnt_qposadr[j]]) for n, j in index.joints.items()},
        aabbs={n: _world_aabb(model, data, g) for n, g in index.geoms.items()},
        eef_pos=data.site_xpos[robot.eef_site_id].copy(),
        eef_mat=data.site_xmat[robot.eef_site_id].reshape(3, 3).copy(),
        gripper_qpos=np.array([data.qpos[i] for i in robot._ref_gripper_joint_pos_indexes]),
        gripper_action=np.array(robot.gripper.current_action, dtype=np.float64),
        contacts=frozenset(touching_left & touching_right),
        local_aabbs={n: _local_aabb(model, data, g, index.bodies[n]) for n, g in index.geoms.items()},
        joint_axes={n: data.xaxis[j].copy() for n, j in index.joints.items()},
        joint_anchors={n: data.xanchor[j].copy() for n, j in index.joints.items()},
        joint_parts={n: _part_boxes(model, data, g) for n, g in index.joint_geoms.items()},
        touching=frozenset(pairs),
        geom_boxes={n: _oriented_boxes(model, data, g) for n, g in index.geoms.items()},
        robot_base=data.xpos[index.robot_base].copy(),
    )


def _oriented_boxes(model: mujoco.MjModel, data: mujoco.MjData, geom_ids: np.ndarray) -> Boxes:
    mats = data.geom_xmat[geom_ids].reshape(-1, 3, 3)
    center = data.geom_xpos[geom_ids] + np.einsum("nij,nj->ni", mats, model.geom_aabb[geom_ids, :3])
    return Boxes(center=center, rot=mats.copy(), half=model.geom_aabb[geom_ids, 3:].copy())


def _part_boxes(model: mujoco.MjModel, data: mujoco.MjData, geom_ids: np.ndarray) -> np.ndarray:
    """float64[n, 2, 3]: one world box per geom."""
    if len(geom_ids) == 0:
        return np.zeros((0, 2, 3))
    c, h = _geom_boxes(model, data, geom_ids)
    return np.stack([c - h, c + h], axis=1)
