"""Privileged scene readout for scripted experts: object and region poses, world AABBs, fixture joints."""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from vvlaps.sim.types import Pose, Scene


@dataclass(frozen=True)
class _Index:
    """Name ↔ id tables, built once per env (model ids never change: we never recompile)."""

    bodies: dict[str, int]
    sites: dict[str, int]
    geoms: dict[str, np.ndarray]  # object name -> its colliding geom ids
    geom_owner: dict[int, str]
    joints: dict[str, int]  # articulated fixture joints (hinge / slide outside the robot)
    left_finger: frozenset[int]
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
        ids = [g for g in range(model.ngeom) if model.geom_bodyid[g] in sub and model.geom_contype[g]]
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
        kind = model.jnt_type[j]
        if name and name not in robot_joints and kind in (mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_SLIDE):
            joints[name] = j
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
        left_finger=ids(("left_finger", "left_fingerpad")),
        right_finger=ids(("right_finger", "right_fingerpad")),
    )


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
    for c in data.contact[: data.ncon]:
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
    )
