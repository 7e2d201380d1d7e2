"""MkDocs hook: the pages' generated parts, computed from the package so they cannot drift from it.

A page asks for a part with an HTML comment on a line of its own:

* ``<!-- omniform: scenario NAME -->``: the scenario's summary table (ids, agents, spaces in every
  observation mode, timing) and its followers, read from the loaded scenario and a built environment;
* ``<!-- omniform: layout summary|header|point -->``: an observation layout by index, from
  ``omniform_env.env.layouts``;
* ``<!-- omniform: runs -->``: the index of the result folders under ``docs/results/``.

Each folder ``docs/results/<run>/`` also gets a generated page (``results/<run>/index.md``, unless the
folder has its own) that lists its files, shows its plots and its resolved config, so a figure quoted
anywhere can link to the run it came from.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

from mkdocs.structure.files import File

MARKER = re.compile(r"^<!-- omniform: (\w+) ?([\w.-]*) -->$", re.MULTILINE)
MODES = ("oracle", "features", "segmented", "image", "image_segmented")
_RESULTS = "results"


def _run_dirs(docs_dir: Path) -> list[Path]:
    root = docs_dir / _RESULTS
    return sorted(p for p in root.iterdir() if p.is_dir()) if root.is_dir() else []


def _run_page(run: Path, docs_dir: Path) -> str:
    name = run.name
    lines = [f"# Run `{name}`", ""]
    notes = run / "notes.md"
    if notes.is_file():  # the run's own account, first (its title becomes a section)
        lines += ["#" + notes.read_text().lstrip(), ""]
    config = run / "config.yaml"
    command = None
    results = run / "results.json"
    if results.is_file():
        try:
            data = json.loads(results.read_text())
        except ValueError:
            data = {}
        if isinstance(data, dict):
            command = data.get("command") or (data.get("config") or {}).get("command")
    if command:
        lines += ["The command that wrote it:", "", "```bash", str(command), "```", ""]
    files = sorted(p for p in run.rglob("*") if p.is_file() and p.name != "notes.md")
    lines += ["| file | size |", "|---|---|"]
    for p in files:
        rel = p.relative_to(run).as_posix()
        lines.append(f"| [`{rel}`]({rel}) | {p.stat().st_size:,} B |")
    lines.append("")
    for p in files:
        if p.suffix in (".png", ".gif", ".jpg", ".svg"):
            rel = p.relative_to(run).as_posix()
            lines += [f"![{rel}]({rel})", ""]
    if config.is_file():
        text = config.read_text()
        if len(text) > 6000:
            text = text[:6000] + "\n# ... (truncated here; the file has the rest)\n"
        lines += ["The resolved configuration (`config.yaml`):", "", "```yaml", text.rstrip(), "```", ""]
    table = run / "table.txt"
    if table.is_file():
        lines += ["The printed table (`table.txt`):", "", "```", table.read_text().rstrip(), "```", ""]
    return "\n".join(lines)


def on_files(files, config):
    docs_dir = Path(config["docs_dir"])
    for run in _run_dirs(docs_dir):
        uri = f"{_RESULTS}/{run.name}/index.md"
        if files.get_file_from_path(uri) is None:
            files.append(File.generated(config, uri, content=_run_page(run, docs_dir)))
    return files


def _layout(which: str) -> str:
    from omniform_env.env import layouts

    layout = {"summary": layouts.SUMMARY_LAYOUT, "header": layouts.HEADER_LAYOUT, "point": layouts.POINT_LAYOUT}[which]
    rows = ["| index | name | quantity | units |", "|---|---|---|---|"]
    for idx, (name, _size, quantity, units) in zip(layouts.layout_indices(layout), layout):
        rows.append(f"| {idx} | `{name}` | {quantity} | {units} |")
    return "\n".join(rows)


def _space(space) -> str:
    from gymnasium import spaces

    if isinstance(space, spaces.Dict):
        return ", ".join(f"`{k}`: {_space(v)}" for k, v in space.spaces.items())
    low, high = space.low.min(), space.high.max()
    return f"`Box({low:g}, {high:g}, {space.shape}, {space.dtype})`"


def _scenario(name: str) -> str:
    import omniform_env
    from omniform_env.env.registration import NAMESPACE

    sc = omniform_env.load_scenario(name)
    env = omniform_env.make(name)
    agent = env.possible_agents[0]
    rows = [
        "| property | value |",
        "|---|---|",
        f"| PettingZoo | `pettingzoo.make(\"parallel\", \"{NAMESPACE}/{sc.task_id}\")` |",
        f"| Gymnasium | `gymnasium.make(\"{NAMESPACE}/{sc.task_id}\")` (one agent: all followers) |",
        f"| by name | `omniform_env.make(\"{name}\", **overrides)` |",
        f"| scenario file | `configs/scenarios/{name}.yaml` |",
        f"| agents | {len(env.possible_agents)}: `{'`, `'.join(env.possible_agents)}` |",
        f"| action space (each agent) | {_space(env.action_space(agent))}, scaled to (v_f, omega_f) "
        f"by the `actuators` block (v_max {sc.v_max:g}, omega_max {sc.omega_max:g}, "
        f"limits {'on' if sc.actuator_limits else 'off'}) |",
    ]
    for mode in MODES:
        obs = omniform_env.make(name, obs_mode=mode).observation_space(agent)
        default = " (default)" if mode == sc.obs_mode else ""
        rows.append(f"| observation, `obs_mode=\"{mode}\"`{default} | {_space(obs)} |")
    rows += [
        f"| state space (`env.state()`) | {_space(env.state_space)} |",
        f"| step, duration | dt = {sc.dt:g} s, {sc.duration:g} s = {sc.num_steps} steps |",
        f"| leaders | {len(sc.leaders)}, schedule "
        f"{'random at each reset' if sc.random_schedule else 'fixed'} |",
        f"| initial pose noise | xy {sc.init_noise_xy:g}, theta {sc.init_noise_theta:g} |",
        f"| reward | -‖e‖ − {sc.effort_weight:g} ‖a‖², minus {sc.termination_penalty:g} on termination |",
        f"| episode ends | lost robot: {'yes' if sc.terminate_lost else 'no'}, "
        f"collision: {'yes' if sc.terminate_collision else 'no'}, truncation after {sc.num_steps} steps |",
        "",
        "| follower | follows | r_d | alpha_d [deg] |",
        "|---|---|---|---|",
    ]
    import math

    for f in sc.followers:
        rows.append(f"| `{f.name}` | `{f.follows}` | {f.r_d:.4g} | {math.degrees(f.alpha_d):.4g} |")
    rows += [
        "",
        "### Arguments",
        "",
        "| argument | meaning |",
        "|---|---|",
        f"| `obs_mode` | one of {', '.join(f'`{m}`' for m in MODES)} (default `{sc.obs_mode}`) |",
        "| `render_mode` | `\"rgb_array\"` or `\"human\"` (the `render` extra): "
        "the top-down view with each camera's image |",
        "| any scenario key | an override of the file's value, nested keys as mappings: "
        "`dt=0.1`, `actuators={\"limits\": True}`, `sensor={\"max_features\": 128}`; "
        "an unknown key or a bad value is an error that names it |",
        "| `view` (Gymnasium only) | `\"centralised\"` (default: one agent acting for every follower) or "
        "`\"single_follower\"` (one learner, the others run eq. 13) |",
        "| `learner` (Gymnasium, `single_follower`) | the index of the learning follower |",
    ]
    return "\n".join(rows)


def _runs(docs_dir: Path) -> str:
    rows = ["| run | files |", "|---|---|"]
    for run in _run_dirs(docs_dir):
        n = sum(1 for p in run.rglob("*") if p.is_file())
        rows.append(f"| [`{run.name}`]({run.name}/index.md) | {n} |")
    return "\n".join(rows)


def on_page_markdown(markdown, page, config, files):
    docs_dir = Path(config["docs_dir"])

    def part(match):
        kind, arg = match.group(1), match.group(2)
        if kind == "scenario":
            return _scenario(arg)
        if kind == "layout":
            return _layout(arg)
        if kind == "runs":
            return _runs(docs_dir)
        raise ValueError(f"{page.file.src_uri}: unknown generated part {kind!r}")

    return MARKER.sub(part, markdown)
