"""Small agentview images of a search's nodes, rendered from their exact snapshots after the episode.

`vvlaps run/compare --tree-images N` puts them into the tree records (``"thumbnails"``: node id -> PNG data URL)
and the viewer shows a node's image when it is clicked. They are rendered after the episode has ended, so they
cost its budget nothing. PNG, not a lossy format: a thumbnail decodes to exactly the render of its node's state.
"""

from __future__ import annotations

import base64
import io

import numpy as np

from vvlaps.sim.types import AGENTVIEW, CameraSpec

PREFIX = "data:image/png;base64,"


def encode_png(image: np.ndarray) -> str:
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(image).save(buf, format="PNG", optimize=True)
    return PREFIX + base64.b64encode(buf.getvalue()).decode("ascii")


def decode_png(url: str) -> np.ndarray:
    from PIL import Image

    return np.asarray(Image.open(io.BytesIO(base64.b64decode(url.removeprefix(PREFIX)))).convert("RGB"))


def node_thumbnails(sim, tree, n: int, size: int = 64) -> dict[str, str]:
    """The agentview (as the policy sees it) at the first ``n`` nodes of ``tree`` in creation order.

    Restores each node's snapshot into ``sim``: call it when the episode is over."""
    cam = CameraSpec(AGENTVIEW, size, size)
    out: dict[str, str] = {}
    for v in range(min(n, tree.size)):
        if tree.states[v] is None:
            continue
        sim.restore(tree.states[v])
        out[str(v)] = encode_png(sim.render(cam))
    return out
