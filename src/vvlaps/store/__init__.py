"""Results on disk, below `grid/` (the only writer) and `report/` and `value/` (readers).

- `results`: `ResultStore`, the SQLite results store (WAL, one transaction per episode, UNIQUE keys), and the
  action blobs' encoding;
- `keys`: an episode's key, the episodes a stored, resolved grid config stands for, and where its trees go.
"""

from vvlaps.store.keys import GridEpisode, episode_key, grid_episodes, trees_dir, videos_dir
from vvlaps.store.results import ResultStore, decode_actions, encode_actions

__all__ = [
    "GridEpisode",
    "ResultStore",
    "decode_actions",
    "encode_actions",
    "episode_key",
    "grid_episodes",
    "trees_dir",
    "videos_dir",
]
