"""``boss episodes view``: a run's episode logs as static, self-contained HTML pages.

One index page lists the run's episodes, with filters by worker, outcome, library version and
chain text. There is one page per episode, with a timeline slider over its steps. At each
step the page shows:

* the picture: the logged ``/frame`` of the step, or one re-rendered by playing the episode
  again from its logged start state with its logged actions (:meth:`Scene.replay`: the
  household's map beside the agent's view, the kitchen's two cameras), checked step by step
  against the logged observations;
* the active skill and its language, the action, the reward and V(s, z) (runs that log it:
  ``boss bootstrap --log-values``, the default), with V over the episode as a line;
* the skills as a lane of segments, coloured by outcome, with a marker at the step;
* the LLM's transcripts, each at the step it was asked.

Everything a page needs is inside it: the pictures as data URIs, the script and style inline.
No network is used at view time, so a page opened from disk or copied elsewhere shows the
same. ``--serve`` serves the folder on 127.0.0.1.
"""

from __future__ import annotations

import base64
import contextlib
import functools
import html
import http.server
import io
import json
from pathlib import Path

import numpy as np

from boss.envs.scene import scene_of
from boss.episode_log import observation_of, png_bytes, read_episodes, read_file_episodes

INDEX = "index.html"


def episode_page(episode_id: str) -> str:
    """The path of an episode's page, relative to the viewer's folder."""
    return f"episodes/{episode_id}.html"


def write_view(run_dir: Path, out: Path, episode_id: str | None = None,
               picture_every: int = 1) -> list[Path]:
    """Write the viewer of ``run_dir``'s episode logs into ``out``: the index and every
    episode's page (only ``episode_id``'s, if given), with a re-rendered picture every
    ``picture_every`` steps. Returns the pages written."""
    metas = read_episodes(run_dir)
    if episode_id is not None and episode_id not in {m["episode_id"] for m in metas}:
        raise KeyError(f"no episode {episode_id!r} in {run_dir}")
    (out / "episodes").mkdir(parents=True, exist_ok=True)
    index = out / INDEX
    index.write_text(index_html(run_dir, metas))
    pages = [index]
    for file in dict.fromkeys(m["file"] for m in metas):  # each file read once
        for owner, episode in read_file_episodes(Path(file)).items():
            if episode_id is None or owner == episode_id:
                page = out / episode_page(owner)
                page.write_text(episode_html(episode, picture_every))
                pages.append(page)
    return pages


def serve(out: Path, port: int = 8000) -> None:
    """Serve ``out`` on 127.0.0.1:``port`` (any free port if that one is taken) until
    interrupted."""
    handler = functools.partial(http.server.SimpleHTTPRequestHandler, directory=str(out))
    try:
        server = http.server.ThreadingHTTPServer(("127.0.0.1", port), handler)
    except OSError:  # taken
        server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    with server:
        print(f"viewer at http://127.0.0.1:{server.server_address[1]}/{INDEX}  (Ctrl-C stops)",
              flush=True)
        try:
            server.serve_forever()
        except KeyboardInterrupt:
            pass


# --- the index ---------------------------------------------------------------------------------

def _index_row(meta: dict) -> dict:
    return {"id": meta["episode_id"], "page": episode_page(meta["episode_id"]),
            "worker": meta.get("worker_id"), "floorplan": meta["floorplan"],
            "chain": meta["chain"], "outcome": meta["outcome"], "return": meta["return"],
            "length": meta["length"], "library_version": meta.get("library_version"),
            "policy_version": meta.get("policy_version"), "summary": meta.get("summary"),
            "added_skill": meta.get("added_skill"), "task": meta.get("task")}


def index_html(run_dir: Path, metas: list[dict]) -> str:
    rows = [_index_row(m) for m in metas]
    return _page(f"boss episodes: {run_dir.name}", f"""
<h1>{html.escape(str(run_dir))}</h1>
<p id="count"></p>
<div class="filters">
  <label>worker <select id="f-worker"></select></label>
  <label>outcome <select id="f-outcome"></select></label>
  <label>library version <select id="f-library"></select></label>
  <label>chain contains <input id="f-chain" type="search" placeholder="e.g. heat"></label>
</div>
<table id="episodes"><thead><tr><th>episode</th><th>worker</th><th>floorplan</th>
<th>chain</th><th>outcome</th><th>return</th><th>steps</th><th>library</th><th>policy</th>
<th>LLM's name for the chain</th><th>added to the library</th></tr></thead><tbody></tbody></table>
""", "const EPISODES = " + _json(rows) + ";\n" + _INDEX_JS)


_INDEX_JS = r"""
const keys = {worker: "f-worker", outcome: "f-outcome", library_version: "f-library"};
for (const [key, id] of Object.entries(keys)) {
  const select = document.getElementById(id);
  const values = [...new Set(EPISODES.map(e => String(e[key])))].sort();
  select.innerHTML = '<option value="">all</option>' +
    values.map(v => `<option>${esc(v)}</option>`).join("");
  select.onchange = draw;
}
document.getElementById("f-chain").oninput = draw;
function draw() {
  const chain = document.getElementById("f-chain").value.toLowerCase();
  const shown = EPISODES.filter(e => Object.entries(keys).every(([key, id]) => {
    const v = document.getElementById(id).value;
    return v === "" || String(e[key]) === v;
  }) && e.chain.join(" ").toLowerCase().includes(chain));
  document.querySelector("#episodes tbody").innerHTML = shown.map(e => `<tr class="${e.outcome}">
    <td><a href="${e.page}">${esc(e.id)}</a></td><td>${e.worker}</td><td>${esc(e.floorplan)}</td>
    <td>${e.chain.map(esc).join(" &rarr; ")}</td><td>${e.outcome}</td><td>${e.return}</td>
    <td>${e.length}</td><td>${e.library_version}</td><td>${e.policy_version}</td>
    <td>${esc(e.summary || "")}</td><td>${esc(e.added_skill || "")}</td></tr>`).join("");
  document.getElementById("count").textContent =
    `${shown.length} of ${EPISODES.length} episodes`;
}
draw();
"""


# --- an episode ------------------------------------------------------------------------------

def logged_pictures(episode: dict) -> dict[int, bytes]:
    """Step -> PNG of the episode's logged ``/frame`` pictures."""
    return {int(frame["frame_id"].rsplit("/", 1)[1]): base64.b64decode(frame["data"])
            for frame in episode["frames"]}


def replay_of(episode: dict, picture_every: int = 1):
    """The episode played again from its logged start state with its logged actions
    (:meth:`Scene.replay`): (observation, picture or None) before every step and after the
    last."""
    meta = episode["meta"]
    steps = sorted(episode["steps"], key=lambda s: s["t"])
    return scene_of(meta["floorplan"]).replay(meta["floorplan"], meta["start_state"],
                                              [s["action"] for s in steps], picture_every)


def episode_pictures(episode: dict, picture_every: int = 1) -> tuple[dict[int, bytes], dict]:
    """Step -> PNG picture, and how the pictures were made. The logged ``/frame`` pictures are
    kept; every other step is re-rendered by playing the episode again from its logged start
    state with its logged actions (:meth:`Scene.replay`) for as long as the replayed
    observations equal the logged ones. Logs without a start state get what their step
    records alone give (:meth:`Scene.picture_of_step`)."""
    pictures = logged_pictures(episode)
    meta = episode["meta"]
    scene = scene_of(meta["floorplan"])
    steps = sorted(episode["steps"], key=lambda s: s["t"])
    if not meta.get("start_state"):
        for step in steps:
            if step["t"] not in pictures:
                picture = scene.picture_of_step(step)
                if picture is not None:
                    pictures[step["t"]] = png_bytes(picture)
        return pictures, {"replayed": False, "diverged_at": None}
    diverged_at = None
    replay = replay_of(episode, picture_every)
    with contextlib.closing(replay):
        # (the replay also yields the state after the last action: not a step, left out)
        for step, (observation, picture) in zip(steps, replay, strict=False):
            if not _same_observation(observation, observation_of(step, scene)):
                diverged_at = step["t"]  # a picture from here on would show another episode
                break
            if picture is not None and step["t"] not in pictures:
                pictures[step["t"]] = png_bytes(np.asarray(picture, np.uint8))
    return pictures, {"replayed": True, "diverged_at": diverged_at}


def _same_observation(replayed: dict[str, np.ndarray], logged: dict[str, np.ndarray]) -> bool:
    return replayed.keys() >= logged.keys() and all(
        np.array_equal(replayed[k], v) for k, v in logged.items())


def _step_row(step: dict) -> dict:
    return {"t": step["t"], "action": step.get("action_name", str(step.get("action"))),
            "reward": step["reward"], "language": step.get("language", ""),
            "value": step.get("value"),
            "allowed": len(step["allowed_actions"]) if "allowed_actions" in step else None}


def episode_data(episode: dict, picture_every: int = 1) -> dict:
    """What an episode's page shows, as JSON values."""
    meta = episode["meta"]
    steps = sorted(episode["steps"], key=lambda s: s["t"])
    llm = sorted(({"t": entry["transcript"].get("t", meta["length"]), **entry["transcript"]}
                  for entry in episode["llm"]), key=lambda x: x["t"])
    proposals = [x for x in llm if x.get("operation") == "propose"]
    for k, proposal in enumerate(proposals):  # the k-th proposal chose the chain's (k+2)-th skill
        if k + 1 < len(meta["chain"]):
            proposal["chosen"] = meta["chain"][k + 1]
    pictures, replay = episode_pictures(episode, picture_every)
    return {"meta": {k: v for k, v in meta.items() if k not in ("final_observation", "file")},
            "steps": [_step_row(s) for s in steps], "segments": meta["segments"],
            "skills": episode["skills"], "llm": llm,
            "pictures": {str(t): "data:image/png;base64," + base64.b64encode(png).decode()
                         for t, png in sorted(pictures.items())},
            "replay": replay}


def episode_html(episode: dict, picture_every: int = 1) -> str:
    meta = episode["meta"]
    title = f"{meta['episode_id']}: {' -> '.join(meta['chain'])}"
    return _page(title, f"""
<p><a href="../{INDEX}">&larr; all episodes</a></p>
<h1>{html.escape(meta['episode_id'])}</h1>
<p class="facts">{html.escape(meta['floorplan'])} &middot; worker {meta.get('worker_id')}
&middot; outcome <b>{html.escape(meta['outcome'])}</b> &middot; return {meta['return']}
&middot; {meta['length']} steps &middot; policy version {meta.get('policy_version')}
&middot; library version {meta.get('library_version')}
&middot; LLM's name: <b>{html.escape(meta.get('summary') or '-')}</b></p>
<div class="timeline"><input id="slider" type="range" min="0" value="0">
<span id="step-label"></span></div>
<div id="lane" class="lane"><div id="marker" class="marker"></div></div>
<svg id="values" class="values" viewBox="0 0 1000 60" preserveAspectRatio="none"></svg>
<div class="main">
  <div class="picture"><img id="picture" alt="the step's picture"><p id="picture-note"></p></div>
  <table class="step"><tbody>
    <tr><th>skill</th><td id="skill"></td></tr>
    <tr><th>language</th><td id="language"></td></tr>
    <tr><th>action</th><td id="action"></td></tr>
    <tr><th>reward</th><td id="reward"></td></tr>
    <tr><th>V(s, z)</th><td id="value"></td></tr>
    <tr><th>return so far</th><td id="return"></td></tr>
    <tr><th>allowed actions</th><td id="allowed"></td></tr>
  </tbody></table>
</div>
<h2>LLM</h2>
<div id="llm"></div>
""", "const EPISODE = " + _json(episode_data(episode, picture_every)) + ";\n" + _EPISODE_JS)


_EPISODE_JS = r"""
const steps = EPISODE.steps, segs = EPISODE.segments, length = steps.length;
const slider = document.getElementById("slider");
slider.max = Math.max(length - 1, 0);
const pictureSteps = Object.keys(EPISODE.pictures).map(Number).sort((a, b) => a - b);
const lane = document.getElementById("lane");
segs.forEach((s, i) => {
  const div = document.createElement("div");
  div.className = "segment " + (s.success ? "success" : "failure");
  div.style.left = (100 * s.start / length) + "%";
  div.style.width = (100 * (s.end - s.start) / length) + "%";
  div.title = `${s.annotation}: steps ${s.start}-${s.end - 1}, ${s.success ? "done" : "failed"}`;
  div.textContent = s.annotation;
  div.onclick = () => show(s.start);
  lane.appendChild(div);
});
document.getElementById("llm").innerHTML = EPISODE.llm.length ? EPISODE.llm.map((x, i) => `
  <details class="llm" id="llm-${i}" data-t="${x.t}"><summary>step ${x.t}: ${esc(x.operation)}
  ${x.summary ? "&rarr; <b>" + esc(x.summary) + "</b>" : topChoices(x)} ${chosen(x)}
  ${facts(x)}</summary>
  <pre>${esc(JSON.stringify(x, null, 1))}</pre></details>`).join("")
  : "<p>No LLM call in this episode.</p>";
function topChoices(x) {  // a proposal's likeliest next skills
  const top = Object.entries(x.distribution || {}).sort((a, b) => b[1] - a[1]).slice(0, 3);
  return top.length ? "&rarr; " + top.map(([s, p]) => `${esc(s)} ${p.toFixed(2)}`).join(", ")
    : "";
}
function chosen(x) {  // the skill the loop drew from the proposal's distribution
  if (x.chosen === undefined) return "";
  const p = (x.distribution || {})[x.chosen];
  return `; drew <b>${esc(x.chosen)}</b>` + (p === undefined ? "" : ` (${p.toFixed(2)})`);
}
function facts(x) {
  const parts = [x.model, x.latency_ms !== undefined ? x.latency_ms + " ms" : undefined,
                 x.cache_hit ? "cached" : undefined].filter(p => p !== undefined);
  return parts.length ? "(" + parts.map(esc).join(", ") + ")" : "";
}
const logged = steps.filter(s => s.value !== null && s.value !== undefined);
const chart = document.getElementById("values");
if (logged.length) {  // V(s, z) over the episode, the step marked
  const vs = logged.map(s => s.value), lo = Math.min(...vs), hi = Math.max(...vs);
  const y = v => 55 - 50 * (hi > lo ? (v - lo) / (hi - lo) : 0.5);
  const x = t => 1000 * (t + 0.5) / length;
  chart.innerHTML = `<polyline fill="none" stroke="#1565c0" stroke-width="2"
    vector-effect="non-scaling-stroke" points="${logged.map(s => x(s.t) + "," + y(s.value))
    .join(" ")}"/><line id="value-marker" y1="0" y2="60" stroke="#111"
    vector-effect="non-scaling-stroke"/>
    <title>V(s, z): ${lo.toFixed(3)} to ${hi.toFixed(3)}</title>`;
} else {
  chart.style.display = "none";
}
function segmentAt(t) { return segs.find(s => s.start <= t && t < s.end); }
function show(t) {
  t = Math.max(0, Math.min(length - 1, t));
  slider.value = t;
  const step = steps[t], seg = segmentAt(t);
  document.getElementById("step-label").textContent = `step ${t} of ${length}`;
  document.getElementById("skill").textContent = seg ?
    `${seg.annotation} (${seg.success ? "completed" : "failed"} at step ${seg.end - 1})` : "-";
  document.getElementById("language").textContent = step.language || "-";
  document.getElementById("action").textContent = step.action;
  document.getElementById("reward").textContent = step.reward;
  document.getElementById("value").textContent =
    step.value === null || step.value === undefined ? "not logged" : step.value.toFixed(4);
  const vm = document.getElementById("value-marker");
  if (vm) { vm.setAttribute("x1", 1000 * (t + 0.5) / length);
            vm.setAttribute("x2", 1000 * (t + 0.5) / length); }
  document.getElementById("return").textContent =
    steps.slice(0, t + 1).reduce((a, s) => a + s.reward, 0);
  document.getElementById("allowed").textContent = step.allowed ?? "-";
  const at = pictureSteps.filter(p => p <= t).pop();
  const img = document.getElementById("picture");
  if (at === undefined) { img.removeAttribute("src"); } else { img.src = EPISODE.pictures[at]; }
  const replay = EPISODE.replay;
  document.getElementById("picture-note").textContent = at === undefined ?
    "no picture logged yet" : (at === t ? `step ${t}` : `picture of step ${at}`) +
    (replay.replayed && replay.diverged_at !== null && t >= replay.diverged_at ?
     ` (the replay left the logged observations at step ${replay.diverged_at}; ` +
     "from there on only logged frames are shown)" : "");
  document.getElementById("marker").style.left = (100 * (t + 0.5) / length) + "%";
  document.querySelectorAll(".llm").forEach(d => {
    d.classList.toggle("current", Number(d.dataset.t) === t);
    d.classList.toggle("past", Number(d.dataset.t) < t);
  });
  history.replaceState(null, "", "#t=" + t);
}
slider.oninput = () => show(Number(slider.value));
document.addEventListener("keydown", e => {
  if (e.key === "ArrowRight") show(Number(slider.value) + 1);
  if (e.key === "ArrowLeft") show(Number(slider.value) - 1);
});
const m = location.hash.match(/t=(\d+)/);
show(m ? Number(m[1]) : 0);
"""


# --- shared ------------------------------------------------------------------------------------

def _json(value) -> str:
    """JSON that is safe inside a <script> element."""
    return json.dumps(value).replace("</", "<\\/")


_STYLE = """
body { font: 14px/1.4 system-ui, sans-serif; margin: 1.2em; color: #222; }
h1 { font-size: 1.3em; } table { border-collapse: collapse; }
th, td { padding: 2px 8px; text-align: left; border-bottom: 1px solid #ddd; }
#episodes td:first-child { white-space: nowrap; }
tr.success td:nth-child(5) { color: #137333; } tr.failure td:nth-child(5) { color: #b3261e; }
.filters label { margin-right: 1.2em; }
.timeline { display: flex; align-items: center; gap: 1em; margin: 1em 0 .4em; }
#slider { flex: 1; }
.lane { position: relative; height: 28px; background: #f1f1f1; margin-bottom: 1em; }
.segment { position: absolute; top: 2px; height: 24px; overflow: hidden; white-space: nowrap;
  font-size: 12px; line-height: 24px; padding: 0 4px; box-sizing: border-box; cursor: pointer;
  border-right: 2px solid #fff; color: #fff; }
.segment.success { background: #2e7d32; } .segment.failure { background: #c62828; }
.values { width: 100%; height: 60px; background: #f7f9fc; margin-bottom: 1em; }
.marker { position: absolute; top: 0; width: 2px; height: 28px; background: #111; z-index: 2; }
.main { display: flex; gap: 2em; align-items: flex-start; }
.picture img { width: 336px; image-rendering: pixelated; border: 1px solid #ccc; }
.llm { margin: .3em 0; } .llm.current summary { background: #fff3b0; }
.llm.past summary { color: #555; } pre { font-size: 12px; white-space: pre-wrap; }
"""

_ESCAPE_JS = """
function esc(s) { return String(s).replace(/[&<>"']/g, c => ({"&": "&amp;", "<": "&lt;",
  ">": "&gt;", '"': "&quot;", "'": "&#39;"}[c])); }
"""


def _page(title: str, body: str, script: str) -> str:
    return f"""<!doctype html>
<html lang="en"><head><meta charset="utf-8"><title>{html.escape(title)}</title>
<style>{_STYLE}</style></head>
<body>{body}
<script>{_ESCAPE_JS}{script}</script>
</body></html>
"""


def export_gif(episode: dict, path: Path, frame_ms: int = 120) -> int:
    """Write the episode's pictures as an animated GIF, one per step where the episode can
    be replayed (as ``boss episodes view`` draws them), else its logged frames; returns the
    number of frames."""
    from PIL import Image

    pictures, _ = episode_pictures(episode)
    frames = [Image.open(io.BytesIO(png)).convert("RGB") for _, png in sorted(pictures.items())]
    if not frames:
        raise ValueError("the episode has no pictures: it was logged with frame_every=0 "
                         "before episodes logged their start state")
    frames[0].save(path, save_all=True, append_images=frames[1:], duration=frame_ms, loop=0)
    return len(frames)
