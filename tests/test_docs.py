"""The docs run as written: every shell block of README.md and docs/guide.md, in order, in a fresh
copy of the repository (its tracked files only: what a clone has), fails the test when it fails.

The rule (docs/decisions.md, "Docs that run"): every ```bash or ```sh block runs, from the
copy's root, with ``rigkit`` on PATH and ``.venv`` pointing at the running interpreter's venv,
unless the line just above its fence is a marker comment:

- ``<!-- doc-test: skip (REASON) -->``: never run here. Only for blocks that install (a venv,
  pip), run the test suite itself (this test would recurse), or need hardware (a RealSense, a
  webcam). The reason is required, and other reasons are refused, so a block cannot be skipped
  just because it broke.
- ``<!-- doc-test: needs-data -->``: the block reads ``../shared/data`` (the development set-up);
  it runs when that folder exists (always in CI) and is skipped otherwise.

Blocks of one document share the folder, so a later block may use what an earlier one wrote
(the demo's files, the calibration sample), exactly as a reader following the page would.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from rigkit.datasets import find_data_root

REPO = Path(__file__).resolve().parents[1]
DOCS = ["README.md", "docs/guide.md"]
SKIP_REASONS = ("installs", "runs the test suite", "needs a RealSense", "needs a camera")
FENCE = re.compile(r"^```(\w*)[^\n]*\n(.*?)^```[ \t]*$", re.M | re.S)
MARK = re.compile(r"<!--\s*doc-test:\s*(.*?)\s*-->\s*$")


def shell_blocks(text: str) -> list[tuple[int, str, str | None]]:
    """(line number, code, marker or None) of every ```bash / ```sh block of a markdown text."""
    out = []
    for m in FENCE.finditer(text):
        if m.group(1) not in ("bash", "sh"):
            continue
        line = text.count("\n", 0, m.start()) + 1
        before = text[: m.start()].rstrip("\n").rsplit("\n", 1)[-1]
        mark = MARK.search(before)
        out.append((line, m.group(2), mark.group(1) if mark else None))
    return out


def _fresh_copy(dest: Path) -> Path:
    """The repository's tracked (and new, not ignored) files, copied to dest: a clean clone."""
    root = dest / "rigkit"
    files = subprocess.run(
        ["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
        cwd=REPO,
        capture_output=True,
        check=True,
    ).stdout.split(b"\0")
    for f in filter(None, files):
        src = REPO / os.fsdecode(f)
        if src.is_file():  # a file deleted but not yet committed is listed too
            (root / os.fsdecode(f)).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(src, root / os.fsdecode(f))
    (root / ".venv").symlink_to(Path(sys.prefix), target_is_directory=True)
    data = find_data_root(REPO)
    if data is not None:  # ../shared/data, as the development set-up places it
        (dest / "shared").symlink_to(data.parent, target_is_directory=True)
    return root


def test_marker_rule_is_enforced():
    blocks = shell_blocks(
        "<!-- doc-test: skip (installs) -->\n```bash\npip x\n```\n```sh\nls\n```\n"
    )
    assert blocks == [(2, "pip x\n", "skip (installs)"), (5, "ls\n", None)]
    for doc in DOCS:
        for line, _, mark in shell_blocks((REPO / doc).read_text()):
            ok = mark is None or mark == "needs-data"
            ok = ok or any(mark == f"skip ({r})" for r in SKIP_REASONS)
            assert ok, f"{doc}:{line}: unknown doc-test marker {mark!r}"


def run_blocks(text: str, root: Path, env: dict, has_data: bool) -> tuple[int, str | None]:
    """Run the shell blocks of markdown ``text`` in order in ``root``; stop at the first that
    fails. Returns (blocks run, None) or (blocks run, a report of the failing block)."""
    ran = 0
    for line, code, mark in shell_blocks(text):
        if mark is not None and mark.startswith("skip"):
            continue
        if mark == "needs-data" and not has_data:
            continue
        r = subprocess.run(
            ["bash", "-e", "-o", "pipefail", "-c", code],
            cwd=root,
            env=env,
            capture_output=True,
            text=True,
            timeout=300,
        )
        if r.returncode != 0:
            return ran, (
                f"line {line}: this block failed with exit {r.returncode}:\n{code}\n"
                f"--- stdout ---\n{r.stdout[-3000:]}\n--- stderr ---\n{r.stderr[-3000:]}"
            )
        ran += 1
    return ran, None


def test_a_failing_block_fails_and_stops_the_run(tmp_path):
    text = "```bash\necho a > a.txt\n```\n```bash\ncat missing.txt\n```\n```bash\ntrue\n```\n"
    ran, failure = run_blocks(text, tmp_path, dict(os.environ), False)
    assert ran == 1 and "line 4" in failure and "missing.txt" in failure
    assert (tmp_path / "a.txt").read_text() == "a\n"
    needs = "<!-- doc-test: needs-data -->\n```bash\nfalse\n```\n"
    assert run_blocks(needs, tmp_path, dict(os.environ), False) == (0, None)


@pytest.mark.parametrize("doc", DOCS)
def test_every_shell_block_runs(doc, tmp_path):
    if shutil.which("git") is None or not (REPO / ".git").exists():
        pytest.skip("needs a git checkout to copy the tracked files from")
    root = _fresh_copy(tmp_path)
    env = dict(os.environ, PATH=f"{Path(sys.executable).parent}{os.pathsep}{os.environ['PATH']}")
    # the package under test is this checkout's (as the clone's editable install is in CI); the
    # copy gives the files a clone has. One package also keeps numba's cache warm across docs.
    env["PYTHONPATH"] = str(REPO)
    env.pop("CI", None)  # the blocks run as a user's shell would
    ran, failure = run_blocks((root / doc).read_text(), root, env, (tmp_path / "shared").exists())
    assert failure is None, f"{doc}, {failure}"
    assert ran >= 3, f"only {ran} blocks of {doc} ran"
