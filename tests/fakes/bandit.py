"""A deterministic chain world for the search, in the spirit of mctx's bandit fakes: no simulator, no GL.

The world is a point on a line. Every action's first dimension pushes it by ``step_size · a[0]``; the task
succeeds once the point reaches ``goal``, and the episode ends at ``max_steps`` control steps. A chunk stops
early at success or at the step limit, and stepping a finished episode raises, exactly as `LiberoSimulator`
does. States are real `SimState` snapshots (position in ``physics[1]``), so the search's exact-state caches key
them by `SimState.digest()` as they do on LIBERO.

`ChainPool` speaks the protocol of `vvlaps.search.pool` (``size``, ``submit``, ``poll``, ``restart``, ``warm_up``,
``close``); `ChainPolicy` and `ChainValue` the interfaces `MCTS` needs of a VLA and a value head. With the
defaults, the reactive policy fails (it covers 27/32 of the distance in the episode) and a search that pushes
harder for a few chunks succeeds. Values in the defaults are binary fractions, so positions are exact.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from vvlaps.errors import ConfigError, EpisodeFinishedError
from vvlaps.policies.base import PolicyOutput
from vvlaps.search.library import ChunkLibrary
from vvlaps.search.mcts import MCTS
from vvlaps.search.pool import StepReply, StepRequest, WorkerDied
from vvlaps.sim.state import SimState
from vvlaps.sim.types import Observation

CHUNK_LEN = 4
INSTRUCTION = "push the point to the goal"


@dataclass(frozen=True)
class ChainWorld:
    goal: float = 1.0
    step_size: float = 0.0625
    max_steps: int = 48
    dt: float = 0.05  # seconds per control step: only for SimState.cur_time
    task_key: str = "bandit/chain"

    def state(self, x: float, t: int = 0) -> SimState:
        """The snapshot at position ``x`` after ``t`` control steps."""
        x = float(x)
        return SimState(
            task_key=self.task_key,
            physics=np.array([t * self.dt, x]),
            body_pos=np.zeros((0, 3)),
            body_quat=np.zeros((0, 4)),
            gripper_action=np.zeros(2),
            goal_pos=np.zeros(3),
            goal_ori=np.eye(3),
            timestep=int(t),
            cur_time=t * self.dt,
            success=x >= self.goal,
        )

    def reset(self, x: float = 0.0) -> SimState:
        return self.state(x, 0)

    @staticmethod
    def position(state: SimState) -> float:
        return float(state.physics[1])

    def done(self, state: SimState) -> bool:
        return state.success or state.timestep >= self.max_steps

    def step(self, state: SimState, actions: np.ndarray) -> tuple[SimState, int]:
        """(successor, actions executed): stops at success or at the step limit, like `step_chunk`."""
        if state.task_key != self.task_key:
            raise ConfigError(f"a {state.task_key} state cannot be stepped in {self.task_key}")
        actions = np.asarray(actions, dtype=np.float64)
        if actions.ndim != 2 or actions.shape[1] != 7 or not np.all(np.isfinite(actions)):
            raise ConfigError(f"actions must be finite with shape [k, 7], got {list(actions.shape)}")
        if self.done(state):
            raise EpisodeFinishedError(f"cannot step {self.task_key}: the episode is over", "restore another state")
        x, steps = self.position(state), 0
        for a in actions[: self.max_steps - state.timestep]:
            x += self.step_size * a[0]
            steps += 1
            if x >= self.goal:
                break
        return self.state(x, state.timestep + steps), steps

    def observe(self, state: SimState) -> Observation:
        """What the policy sees: the position (``ee_pos[0]``) and the elapsed fraction of the episode (``[1]``)."""
        return Observation(
            images={},
            ee_pos=np.array([self.position(state), state.timestep / self.max_steps, 0.0]),
            ee_axis_angle=np.zeros(3),
            gripper_qpos=np.zeros(2),
            joint_pos=np.zeros(7),
            state=state,
        )

    def serve(self, req: StepRequest, policy=None) -> StepReply:
        """What a worker does for one request (`vvlaps.search.pool.serve` on this world); with ``policy``, the
        worker's policy output replaces the observation, as in a `ProcessPool` given a policy factory."""
        nxt, steps = self.step(req.state, req.chunk)
        done = self.done(nxt)
        obs = self.observe(nxt) if req.observe and not done else None
        policy_out = None
        if policy is not None and obs is not None:
            out = policy.act([obs], INSTRUCTION)
            policy_out, obs = (out.chunks[0], out.readouts[0]), None
        return StepReply(nxt, steps, nxt.success, done, obs, sim_s=0.0, render_s=0.0, policy_out=policy_out)

    def replay(self, state: SimState, actions: np.ndarray) -> tuple[SimState, int]:
        """Execute a whole plan from ``state`` (what an episode does with a solved search's actions)."""
        return self.step(state, np.asarray(actions).reshape(-1, 7))


@dataclass
class ChainPool:
    """The simulator pool protocol over a `ChainWorld`, deterministic whatever its size.

    ``size == 1`` behaves like `InProcessPool`: every reply is ready at the next poll. With ``size >= 2`` the
    replies come back one per poll, the newest request first: workers finishing out of order, so the scheduler
    and its virtual loss see several iterations in flight. ``die_at`` lists submission numbers (0-based) whose
    worker dies instead of answering: that poll reports `WorkerDied`, and the slot must be restarted.
    """

    world: ChainWorld
    size: int = 1
    die_at: frozenset[int] = frozenset()
    policy: ChainPolicy | None = None  # the workers' own policy (`ProcessPool(make_policy=...)`)
    submitted: int = 0
    restarts: int = 0
    max_in_flight: int = 0
    warmed_up: bool = False
    closed: bool = False
    _pending: list[tuple[int, StepReply | Exception]] = field(default_factory=list)
    _dead: set[int] = field(default_factory=set)

    def submit(self, slot: int, req: StepRequest) -> None:
        if not 0 <= slot < self.size:
            raise ValueError(f"no worker {slot} in a pool of {self.size}")
        if any(s == slot for s, _ in self._pending):
            raise RuntimeError(f"worker {slot} got a request while busy")  # a real pipe would mix up the replies
        n, self.submitted = self.submitted, self.submitted + 1
        if n in self.die_at or slot in self._dead:  # a dead worker stays dead until restarted, as in ProcessPool
            self._dead.add(slot)
            self._pending.append((slot, WorkerDied(f"worker {slot} died at request {n}")))
        else:
            self._pending.append((slot, self.world.serve(req, self.policy)))
        self.max_in_flight = max(self.max_in_flight, len(self._pending))

    def poll(self, timeout: float = 0.0) -> list[tuple[int, StepReply | Exception]]:
        if self.size == 1:
            out, self._pending = self._pending, []
            return out
        return [self._pending.pop()] if self._pending else []

    def restart(self, slot: int) -> None:
        """A fresh worker: it owes no reply."""
        self._pending = [(s, r) for s, r in self._pending if s != slot]
        self._dead.discard(slot)
        self.restarts += 1

    def warm_up(self, state: SimState, cameras: tuple = (), timeout: float = 0.0) -> None:
        self.warmed_up = True

    def close(self) -> None:
        self.closed = True

    @property
    def idle(self) -> bool:
        """No reply owed: what `MCTS._drain` must leave behind for the next search."""
        return not self._pending


@dataclass
class ChainPolicy:
    """A deterministic 'VLA': every action pushes with ``speed + slope · x``; gripper closed, other dims 0.

    Its readout is [x, elapsed fraction]; it records the size of every batched call.
    """

    speed: float = 0.28125
    slope: float = 0.0
    name: str = "chain-policy"
    chunk_len: int = CHUNK_LEN
    readout_dim: int = 2
    cameras: tuple = ()
    privileged: bool = False
    batches: list[int] = field(default_factory=list)

    def act(self, observations: Sequence[Observation], instruction: str) -> PolicyOutput:
        ee = np.array([o.ee_pos[:2] for o in observations], dtype=np.float64).reshape(-1, 2)
        push = np.clip(self.speed + self.slope * ee[:, 0], -1.0, 1.0)
        chunks = np.zeros((len(ee), self.chunk_len, 7), np.float32)
        chunks[:, :, 0] = push[:, None]
        chunks[:, :, 6] = -1.0
        self.batches.append(len(ee))
        return PolicyOutput(chunks, ee.astype(np.float32))


@dataclass(frozen=True)
class ChainValue:
    """A value head on `ChainPolicy`'s readout: ``clip(scale · x / goal, 0, 1)``."""

    goal: float = 1.0
    scale: float = 1.0
    readout_dim: int = 2

    def __call__(self, readouts: np.ndarray) -> np.ndarray:
        r = np.asarray(readouts, dtype=np.float64)
        return np.clip(self.scale * r[:, 0] / self.goal, 0.0, 1.0)


def chain_library(levels: int = 9) -> ChunkLibrary:
    """``levels`` constant pushes from -1 to 1, each also ramping up and down by ±0.375 over the chunk (exact
    binary fractions), clipped to [-1, 1]: 3·levels chunks of [4, 7]."""
    t = (np.arange(CHUNK_LEN) - (CHUNK_LEN - 1) / 2) * 0.25  # -0.375 ... 0.375
    chunks = []
    for c in np.linspace(-1.0, 1.0, levels):
        for ramp in (0.0, 1.0, -1.0):
            chunk = np.zeros((CHUNK_LEN, 7), np.float32)
            chunk[:, 0] = np.clip(c + ramp * t, -1.0, 1.0)
            chunk[:, 6] = -1.0
            chunks.append(chunk)
    return ChunkLibrary(np.stack(chunks), {"source": "tests/fakes/bandit.py"})


def one_chunk_library(push: float) -> ChunkLibrary:
    """A library of a single constant push: the β sampler has exactly one choice (hand-computable trees)."""
    chunk = np.zeros((1, CHUNK_LEN, 7), np.float32)
    chunk[..., 0], chunk[..., 6] = push, -1.0
    return ChunkLibrary(chunk, {"source": "tests/fakes/bandit.py"})


def run_search(
    world: ChainWorld,
    policy: ChainPolicy,
    library: ChunkLibrary,
    cfg,
    pool: ChainPool | None = None,
    value_fn: ChainValue | None = None,
    seed: int = 0,
    root: SimState | None = None,
    caches=None,
    reuse=None,
):
    """One `MCTS.search` from ``root`` (the world's reset by default) that ends by iterations or success, never
    by the clock: a deterministic search."""
    root = world.reset() if root is None else root
    pool = ChainPool(world) if pool is None else pool
    mcts = MCTS(policy, library, cfg, pool, value_fn=value_fn, seed=seed, caches=caches)
    res = mcts.search(root, world.observe(root), INSTRUCTION, time.perf_counter() + 3600.0, reuse=reuse)
    assert not res.stats.timed_out
    return res
