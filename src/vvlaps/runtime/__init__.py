"""How episodes run, below `eval/`, `data/` and `grid/`: the one episode loop (`rollout`) and the worker
processes (`workers`: spawned pools, per-process simulator and policy caches, thread limits)."""
