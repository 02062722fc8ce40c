"""Settings of the data jobs, light to import: the CLI builds its flags from them (`vvlaps.cli.fields`)."""

from __future__ import annotations

from dataclasses import dataclass, field


@dataclass(frozen=True)
class CollectConfig:
    """A value-data collection's settings (the defaults are the paper's recipe; `vvlaps collect` flags).

    Attributes:
        init_states: fixed init states to roll out from (the paper's value data: 0,3,6,9)
        episodes_per_state: rollouts per (task, init state)
        gamma_per_decision: discount of G_t per decision (one chunk), not per control step
        noise: std of the seeded noise on executed arm actions for episodes k >= 1 (k = 0 is noise-free)
        workers: rollout processes
    """

    init_states: str = "0,3,6,9"
    episodes_per_state: int = field(default=10, metadata={"range": "positive"})
    gamma_per_decision: float = field(default=0.99, metadata={"range": "discount"})
    noise: float = field(default=0.05, metadata={"range": "nonneg"})
    workers: int = field(default=2, metadata={"range": "positive"})
