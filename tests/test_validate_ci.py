"""The CI recipes (.ci/validate-plans.yml, .pre-commit-hooks.yaml): the workflow's validate step and the pre-commit hook, run for real on a
throw-away git repository holding plans and a dtm/ folder."""

from __future__ import annotations

import json
import os
import shlex
import shutil
import subprocess
import sys
from dataclasses import replace

import pytest

from conftest import REPO

try:
    import yaml
except ImportError:  # not a dependency: the two files are read with the small reader below instead
    yaml = None
BIN = os.path.dirname(sys.executable)   # where the venv's nica-mission entry point lives


def _load(path):
    with open(path) as fh:
        text = fh.read()
    return yaml.safe_load(text) if yaml is not None else _mini_yaml(text)


def _mini_yaml(text):
    """Just enough YAML for these two files: top-level ``env``, the job's named steps with ``run: |``
    blocks, and a hook list of ``key: value`` lines."""
    lines = [ln for ln in text.splitlines() if ln.strip()]
    if not any(ln.startswith("jobs:") for ln in lines):
        lines = [ln for ln in lines if not ln.lstrip().startswith("#")]
        hook = {}
        for ln in lines:
            key, _, value = ln.lstrip("- ").partition(":")
            value = value.strip()
            hook[key.strip()] = {"true": True, "false": False}.get(value, value)
        return [hook]
    doc = {"env": {}, True: {"pull_request": {"paths": ["(read without a YAML library)"]}},
           "jobs": {"validate": {"steps": []}}}
    steps = doc["jobs"]["validate"]["steps"]
    section, block, block_indent = None, None, 0
    for ln in lines:
        indent = len(ln) - len(ln.lstrip())
        if block is not None:
            if indent > block_indent:
                block.append(ln)
                continue
            steps[-1]["run"] = "\n".join(b[block_indent + 2:] for b in block) + "\n"
            block = None
        if ln.lstrip().startswith("#"):
            continue
        if indent == 0:
            section = ln.split(":")[0]
        elif section == "env" and indent == 2:
            key, _, value = ln.strip().partition(":")
            doc["env"][key] = value.strip()
        elif ln.strip().startswith("- "):
            steps.append({})
            key, _, value = ln.strip()[2:].partition(":")
            steps[-1][key] = value.strip()
        elif steps and ln.strip().startswith("run:"):
            value = ln.split("run:", 1)[1].strip()
            if value == "|":
                block, block_indent = [], indent
            else:
                steps[-1]["run"] = value
        elif steps and ":" in ln:
            key, _, value = ln.strip().partition(":")
            steps[-1].setdefault(key, value.strip())
    if block is not None:
        steps[-1]["run"] = "\n".join(b[block_indent + 2:] for b in block) + "\n"
    return doc


@pytest.fixture(scope="module")
def plans_repo(tmp_path_factory, default_mission):
    """A git repository with one safe plan, one with a waypoint 20 m too low, and dtm/ (a link)."""
    if shutil.which("git") is None or shutil.which("bash") is None:
        pytest.skip("git and bash are needed")
    from nica_mission.formats import write_mission

    root = tmp_path_factory.mktemp("plans_repo")
    os.symlink(os.path.join(REPO, "dtm"), root / "dtm")
    (root / "missions").mkdir()
    write_mission(root / "missions" / "safe.plan", default_mission)
    items = list(default_mission.items)
    items[5] = replace(items[5], z=280.0)   # terrain frame, S_d of the workflow's limits: 300
    write_mission(root / "missions" / "low.waypoints", replace(default_mission, items=tuple(items)))
    env = {**os.environ, "GIT_AUTHOR_NAME": "t", "GIT_AUTHOR_EMAIL": "t@t", "GIT_COMMITTER_NAME": "t",
           "GIT_COMMITTER_EMAIL": "t@t"}
    subprocess.run(["git", "init", "-q"], cwd=root, check=True, env=env)
    subprocess.run(["git", "add", "missions"], cwd=root, check=True, env=env)
    return root


def _workflow():
    return _load(os.path.join(REPO, ".ci", "validate-plans.yml"))


def _step(wf, name):
    return next(s for s in wf["jobs"]["validate"]["steps"] if s.get("name") == name)


def _bash(script, cwd, env):
    env = {**os.environ, **env, "PATH": BIN + os.pathsep + os.environ.get("PATH", "")}
    return subprocess.run(["bash", "-e", "-o", "pipefail", "-c", script], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=120)


def test_workflow_validate_step_fails_on_the_low_plan_and_reports(plans_repo):
    wf = _workflow()
    env = {k: str(v) for k, v in wf["env"].items()}
    env["LIMITS"] = "--dtm dtm/ --clearance 300 --max-turn 60 --ceiling 4800"
    run = _bash(_step(wf, "Validate every plan")["run"], plans_repo, env)
    assert run.returncode == 1, run.stdout + run.stderr
    report = json.loads((plans_repo / "validate-report.json").read_text())
    status = {os.path.basename(f["file"]): f["status"] for f in report["files"]}
    assert status == {"safe.plan": "ok", "low.waypoints": "violations"}
    assert "seq 5" in run.stdout
    draw = _bash(_step(wf, "Draw the failing plans")["run"], plans_repo, env)
    assert draw.returncode == 0, draw.stderr
    assert os.listdir(plans_repo / "figures") == ["low.waypoints.png"]


def test_workflow_passes_when_every_plan_is_safe(plans_repo):
    wf = _workflow()
    # The low waypoint (280 m AGL) is ~98 m above the conservative terrain there: both plans clear 50 m.
    env = {"LIMITS": "--dtm dtm/ --clearance 50"}
    run = _bash(_step(wf, "Validate every plan")["run"], plans_repo, env)
    assert run.returncode == 0, run.stdout + run.stderr
    assert wf[True]["pull_request"]["paths"]   # YAML 1.1 reads the key `on` as true


def test_the_small_reader_reads_what_yaml_reads():
    if yaml is None:
        pytest.skip("no YAML library to compare with")
    for name in (".ci/validate-plans.yml", ".pre-commit-hooks.yaml"):
        with open(os.path.join(REPO, name)) as fh:
            text = fh.read()
        full, mini = yaml.safe_load(text), _mini_yaml(text)
        if isinstance(full, list):
            assert mini == full
        else:
            assert {k: str(v) for k, v in full["env"].items()} == mini["env"]
            runs = lambda doc: {st["name"]: st["run"] for st in doc["jobs"]["validate"]["steps"] if "run" in st}
            assert runs(mini) == runs(full)


def test_pre_commit_hook_entry(plans_repo):
    (hook,) = _load(os.path.join(REPO, ".pre-commit-hooks.yaml"))
    assert hook["language"] == "python" and hook["require_serial"] is True
    import re

    files = ["missions/safe.plan", "missions/low.waypoints", "README.md"]
    staged = [f for f in files if re.search(hook["files"], f)]
    assert staged == files[:2]
    args = ["--dtm", "dtm/", "--clearance", "300"]
    # pre-commit runs: entry + args + the staged files
    cmd = shlex.join([*shlex.split(hook["entry"]), *args])
    ok = _bash(f"{cmd} missions/safe.plan", plans_repo, {})
    assert ok.returncode == 0 and ok.stdout == "" and ok.stderr == ""
    bad = _bash(f"{cmd} {' '.join(staged)}", plans_repo, {})
    assert bad.returncode == 1 and "low.waypoints: 2 violations" in bad.stdout
