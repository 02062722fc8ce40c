"""`vvlaps view` on records of real chain-world searches (tests/fakes/bandit.py): one self-contained page per tree,
an index per folder, one-line errors (exit 2) on bad input. The page's script runs under node on a minimal DOM
when node is installed (a stand-in for a browser: it checks what a click and the timeline do)."""

from __future__ import annotations

import html
import itertools
import json
import re
import shutil
import subprocess

import numpy as np
import pytest

from fakes.bandit import ChainPolicy, ChainPool, ChainValue, ChainWorld, chain_library, run_search
from vvlaps.cli import main
from vvlaps.search.config import get_preset
from vvlaps.search.record import build_record, write_tree
from vvlaps.viewer.layout import tidy_layout
from vvlaps.viewer.page import initial_zoom, render_page
from vvlaps.viewer.thumbnails import encode_png

CFG = get_preset("paper").replace(expansion="all")


@pytest.fixture(scope="module")
def records() -> list[dict]:
    """Three decisions: a value-guided solved search, a VLAPS one, and an unsolved one."""
    world, lib = ChainWorld(), chain_library()
    a = run_search(world, ChainPolicy(), lib, CFG, value_fn=ChainValue(), seed=1)
    b = run_search(world, ChainPolicy(), lib, get_preset("paper"), seed=1)
    slow = get_preset("paper").replace(iterations=6, rollout_steps=8, terminate_on_success=False)
    c = run_search(world, ChainPolicy(speed=0.03125), lib, slow, seed=2)
    return [build_record(a, 0, CFG), build_record(b, 1, get_preset("paper")), build_record(c, 2, slow)]


def embedded(page: str) -> dict:
    m = re.search(r'<script type="application/json" id="tree-data">(.*?)</script>', page, re.S)
    assert m, "the record is embedded"
    return json.loads(m.group(1))


def test_a_page_holds_every_node_and_the_record(tmp_path, records, capsys):
    rec = records[0]
    tree = write_tree(tmp_path / "decision_000.json.gz", rec)
    assert main(["view", str(tree)]) == 0
    page_path = tmp_path / "decision_000.html"
    assert str(page_path) in capsys.readouterr().out
    page = page_path.read_text()
    ids = {int(i) for i in re.findall(r'<circle id="node-(\d+)"', page)}
    assert ids == set(range(len(rec["nodes"])))
    assert embedded(page) == rec
    assert 'id="panel"' in page and 'data-node=""' in page and 'id="timeline"' in page
    assert "<script src" not in page and "http://" not in page.replace('xmlns="http://www.w3.org/2000/svg"', "")
    for v in rec["executed"][1:]:
        assert re.search(rf'<line id="edge-{v}" class="edge executed', page)
    for n in rec["nodes"]:
        if n["success"]:
            assert re.search(rf'<circle id="node-{n["id"]}" class="[^"]*success', page)
        if n.get("pruned"):
            assert re.search(rf'<circle id="node-{n["id"]}" class="[^"]*pruned', page)
    stats = dict(re.findall(r'<tr id="stat-([\w-]+)"><th>[^<]*</th><td>([^<]*)</td>', page))
    assert stats["iterations"] == str(rec["stats"]["iterations"])
    assert stats["root-psi-vla"] == f"{rec['stats']['root_psi_vla']:.4f}"
    assert set(stats) >= {"time-sim", "time-policy", "time-wall", "root-qv-spread", "root-qv-min", "max-depth"}
    out = tmp_path / "elsewhere.html"  # --out, and a plain .json tree
    assert main(["view", str(write_tree(tmp_path / "d.json", rec)), "--out", str(out)]) == 0
    assert embedded(out.read_text()) == rec


def test_a_string_in_the_record_cannot_end_the_script(records):
    rec = {**records[1], "config": {**records[1]["config"], "note": "</script><b>x</b>"}}
    page = render_page(rec)
    assert embedded(page)["config"]["note"] == "</script><b>x</b>"


def test_a_folder_gets_an_index_with_every_decision(tmp_path, records, capsys):
    trees = tmp_path / "trees"
    trees.mkdir()
    for rec, name in zip(records, ["d10.json.gz", "a_last.json", "b.json.gz"], strict=True):
        write_tree(trees / name, rec)  # names out of decision order: the index sorts by decision
    assert main(["view", str(trees)]) == 0
    assert "3 decision page(s)" in capsys.readouterr().out
    index = (trees / "index.html").read_text()
    rows = re.findall(r'<tr id="decision-(\d+)"><td><a href="([^"]+)">', index)
    assert [int(d) for d, _ in rows] == [0, 1, 2]
    assert [html.unescape(p) for _, p in rows] == ["d10.html", "a_last.html", "b.html"]
    for (d, page), rec in zip(rows, records, strict=True):
        assert embedded((trees / page).read_text())["decision"] == int(d) == rec["decision"]
    out = tmp_path / "site"
    out.mkdir()
    assert main(["view", str(trees), "--out", str(out / "all.html")]) == 0
    assert sorted(p.name for p in out.iterdir()) == ["a_last.html", "all.html", "b.html", "d10.html"]


def test_in_flight_iterations_are_marked_and_small_trees_zoomed_in():
    world = ChainWorld()
    res = run_search(world, ChainPolicy(), chain_library(), get_preset("paper"), ChainPool(world, 2), seed=1)
    rec = build_record(res, 0, get_preset("paper"))
    (flight,) = rec["stats"]["in_flight"]  # the second worker's iteration when the first found the success
    page = render_page(rec)
    for v in flight["path"][1:]:  # not the root, which is on every path
        assert re.search(rf'<circle id="node-{v}" class="[^"]*inflight', page), v
    assert f'id="pending-{flight["path"][-1]}-{flight["candidate"]}"' in page
    others = set(range(len(rec["nodes"]))) - set(flight["path"][1:])
    assert not any(re.search(rf'<circle id="node-{v}" class="[^"]*inflight', page) for v in others)
    svg = re.search(r'<svg id="tree-svg"[^>]*>', page).group(0)
    attr = {a: float(re.search(rf' {a}="([\d.]+)"', svg).group(1)) for a in ("width", "data-width", "data-height")}
    width, data_width, zoom = attr["width"], attr["data-width"], float(re.search(r'data-zoom="([\d.]+)"', svg).group(1))
    assert zoom == initial_zoom(data_width, attr["data-height"])
    assert abs(width - data_width * zoom) <= 1
    assert initial_zoom(80, 60) == 3.0 and initial_zoom(2000, 900) == 1.0, "small trees up to 3x, big ones as drawn"


def test_the_index_shows_each_decisions_frame_and_refuses_other_images(tmp_path, records, capsys):
    trees = tmp_path / "trees"
    trees.mkdir()
    frame = encode_png(np.full((8, 8, 3), 200, np.uint8))
    write_tree(trees / "a.json.gz", {**records[0], "thumbnails": {"0": frame}})  # the root's: the decision's scene
    write_tree(trees / "b.json.gz", records[1])  # recorded without thumbnails: no frame
    assert main(["view", str(trees)]) == 0
    index = (trees / "index.html").read_text()
    assert f'<img id="frame-0" alt="agentview at decision 0" src="{frame}">' in index and 'id="frame-1"' not in index
    bad = tmp_path / "bad"
    bad.mkdir()
    write_tree(bad / "x.json.gz", {**records[0], "thumbnails": {"0": 'x" onerror="alert(1)'}})
    write_tree(bad / "y.json.gz", {**records[1], "thumbnails": {"0": "javascript:alert(1)"}})
    for name in ("x", "y"):
        capsys.readouterr()
        assert main(["view", str(bad / f"{name}.json.gz")]) == 2
        assert "is not a PNG data URL" in one_error_line(capsys)
    assert not list(bad.glob("*.html"))


def one_error_line(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: "), err
    return err[0]


def test_bad_input_exits_2_with_one_line_and_writes_nothing(tmp_path, records, capsys):
    good = write_tree(tmp_path / "good.json.gz", records[2])
    trunc = tmp_path / "trunc.json.gz"
    trunc.write_bytes(good.read_bytes()[:100])
    other = tmp_path / "other.json"
    other.write_text('{"results": [1, 2]}')
    empty = tmp_path / "empty"
    empty.mkdir()
    mixed = tmp_path / "mixed"
    mixed.mkdir()
    shutil.copy(good, mixed / "ok.json.gz")
    shutil.copy(trunc, mixed / "bad.json.gz")
    cases = [
        (["view", str(tmp_path / "missing.json.gz")], "no tree file or directory"),
        (["view", str(trunc)], "truncated or corrupt gzip"),
        (["view", str(other)], "not a valid vvlaps-tree/1 record"),
        (["view", str(empty)], "no tree files"),
        (["view", str(mixed)], "bad.json.gz"),
        (["view", str(good), "--out", str(tmp_path / "no" / "such" / "dir.html")], "does not exist"),
        (["view", str(good), "--out", str(empty)], "is a directory"),
    ]
    for argv, fragment in cases:
        before = sorted(p.name for p in tmp_path.rglob("*"))
        assert main(argv) == 2, argv
        assert fragment in one_error_line(capsys), argv
        assert sorted(p.name for p in tmp_path.rglob("*")) == before, f"{argv} wrote something"


def test_the_tidy_layout_separates_rows_and_centres_parents(records):
    for rec in records:
        nodes = rec["nodes"]
        xs = tidy_layout(nodes)
        assert min(xs) == 0
        by_depth: dict[int, list[float]] = {}
        for n, x in zip(nodes, xs, strict=True):
            by_depth.setdefault(n["depth"], []).append(x)
        for row in by_depth.values():
            row.sort()
            assert all(b - a >= 1 - 1e-9 for a, b in itertools.pairwise(row)), "no two nodes of a row overlap"
        for n in nodes:
            kids = sorted((c for c in n["children"] if c >= 0), key=lambda c: nodes[c]["edge"])
            if kids:
                assert xs[n["id"]] == pytest.approx((xs[kids[0]] + xs[kids[-1]]) / 2)
                assert [xs[c] for c in kids] == sorted(xs[c] for c in kids), "children in candidate order"


DOM = r"""
const fs = require("fs");
const inp = JSON.parse(fs.readFileSync(process.argv[2], "utf8"));
const els = {};
for (const [id, attrs] of Object.entries(inp.elements)) {
  const cls = new Set((attrs["class"] || "").split(/\s+/).filter(Boolean));
  els[id] = {
    id, attrs, listeners: {}, innerHTML: "", textContent: id === "tree-data" ? inp.data : "",
    value: attrs.value, max: attrs.max,
    classList: { add: c => cls.add(c), remove: c => cls.delete(c), contains: c => cls.has(c),
                 toggle: (c, on) => (on ? cls.add(c) : cls.delete(c)) },
    setAttribute(k, v) { this.attrs[k] = String(v); }, getAttribute(k) { return this.attrs[k]; },
    addEventListener(k, f) { (this.listeners[k] = this.listeners[k] || []).push(f); },
  };
}
global.document = { getElementById: id => els[id] || null };
global.setInterval = () => 0; global.clearInterval = () => {};
global.window = { location: { hash: "" } };
new Function(inp.script)();
const out = { initial: els.panel.getAttribute("data-node") };
els["tree-svg"].listeners.click[0]({ target: els["node-" + inp.click] });
out.panel = els.panel.getAttribute("data-node"); out.html = els.panel.innerHTML;
out.selected = els["node-" + inp.click].classList.contains("selected");
els.timeline.value = "0"; els.timeline.listeners.input[0]();
out.visible0 = els["timeline-label"].getAttribute("data-visible");
out.hidden0 = Object.keys(els).filter(k => k.startsWith("node-") && els[k].classList.contains("hidden")).length;
els.timeline.value = els.timeline.max; els.timeline.listeners.input[0]();
out.visibleAll = els["timeline-label"].getAttribute("data-visible");
console.log(JSON.stringify(out));
"""


@pytest.mark.skipif(shutil.which("node") is None, reason="needs node to run the page's script")
def test_the_page_script_fills_the_panel_and_replays_growth(tmp_path, records):
    rec = records[0]
    click = rec["executed"][-1]
    rec = {**rec, "ee_paths": {str(click): [[0.1, 0.0, 1.0], [0.11, 0.0, 1.0], [0.12, 0.01, 0.99]]}}
    page = render_page(rec)
    elements = {}
    for tag in re.finditer(r"<(\w+)\s([^>]*\bid=\"([\w-]+)\"[^>]*)>", page):
        elements[tag.group(3)] = dict(re.findall(r'([\w-]+)="([^"]*)"', tag.group(2)))
    script = re.findall(r"<script>(.*?)</script>", page, re.S)[-1]
    data = re.search(r'id="tree-data">(.*?)</script>', page, re.S).group(1)
    inp = tmp_path / "in.json"
    inp.write_text(json.dumps({"elements": elements, "script": script, "data": data, "click": click}))
    (tmp_path / "dom.js").write_text(DOM)
    proc = subprocess.run(["node", str(tmp_path / "dom.js"), str(inp)], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    out = json.loads(proc.stdout)
    assert out["initial"] == "0", "the root is shown on load"
    assert out["panel"] == str(click) and out["selected"] and f"node {click} (executed)" in out["html"]
    n = rec["nodes"][click]
    assert f"{n['prior']:.4f}" in out["html"] and 'id="panel-chunk"' in out["html"]
    assert out["html"].count("<tr><th>") >= 4 + 17, "the chunk's 4 rows and the node's fields"
    assert 'id="panel-ee"' in out["html"] and "Δ = (20.0, 10.0, -10.0) mm over 2 steps" in out["html"]
    at_start = sum(1 for m in rec["nodes"] if m["created"] <= 0)
    assert int(out["visible0"]) == at_start and out["hidden0"] == len(rec["nodes"]) - at_start
    assert int(out["visibleAll"]) == len(rec["nodes"])
