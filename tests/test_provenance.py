"""provenance.json: the code version read from git, the append-only record across resumes, bad files refused."""

from __future__ import annotations

import json
import subprocess

import pytest

from mixdepth.cli.provenance import code_version, collect_provenance, record_provenance


def _git(repo, *args):
    command = ["git", "-C", str(repo), "-c", "user.name=t", "-c", "user.email=t@t", *args]
    return subprocess.run(command, capture_output=True, text=True, check=True).stdout.strip()


@pytest.fixture()
def repo(tmp_path):
    root = tmp_path / "checkout"
    (root / "pkg").mkdir(parents=True)
    (root / "pkg" / "a.py").write_text("x = 1\n")
    _git(root, "init", "-q")
    _git(root, "add", "-A")
    _git(root, "commit", "-q", "-m", "first")
    return root


def test_clean_checkout_gives_its_head_commit(repo):
    version = code_version(repo / "pkg")
    assert version["commit"] == _git(repo, "rev-parse", "HEAD")
    assert len(version["commit"]) == 40
    assert version["dirty"] is False and version["changed_files"] == []


def test_uncommitted_changes_are_named(repo):
    (repo / "pkg" / "a.py").write_text("x = 2\n")
    (repo / "pkg" / "new.py").write_text("y = 1\n")
    version = code_version(repo / "pkg")
    assert version["dirty"] is True
    joined = "\n".join(version["changed_files"])
    assert "pkg/a.py" in joined and "pkg/new.py" in joined
    # a commit moves the recorded version on and clears the flag
    _git(repo, "add", "-A")
    _git(repo, "commit", "-q", "-m", "second")
    after = code_version(repo / "pkg")
    assert after["commit"] != version["commit"] and after["dirty"] is False


def test_outside_a_checkout_the_commit_is_none_with_a_reason(tmp_path, monkeypatch):
    plain = tmp_path / "installed"
    plain.mkdir()
    monkeypatch.setenv("GIT_CEILING_DIRECTORIES", str(tmp_path))
    version = code_version(plain)
    assert version["commit"] is None and str(plain.resolve()) in version["reason"]


def test_code_in_an_ignored_folder_of_a_checkout_has_no_commit(repo):
    """A package installed into a virtual environment inside some checkout is not that checkout's code."""
    (repo / ".gitignore").write_text("venv/\n")
    installed = repo / "venv" / "site-packages" / "pkg"
    installed.mkdir(parents=True)
    (installed / "a.py").write_text("x = 3\n")
    version = code_version(installed)
    assert version["commit"] is None and "not tracked" in version["reason"]


def test_entries_are_appended_never_replaced(tmp_path):
    first = collect_provenance()
    record_provenance(tmp_path, first)
    second = dict(first, started_utc="later")
    path = record_provenance(tmp_path, second)
    entries = json.loads(path.read_text())
    assert [e["started_utc"] for e in entries] == [first["started_utc"], "later"]
    assert entries[0]["packages"]["torch"] and entries[0]["torch_threads"] >= 1
    # the command as the interpreter was started (this test run: python ... pytest ...), not only the script name
    assert "pytest" in " ".join(entries[0]["command"]) and len(entries[0]["command"]) > 1


@pytest.mark.parametrize("content", ["{not json", '{"a": 1}'])
def test_a_foreign_file_is_refused_and_left_alone(tmp_path, content):
    path = tmp_path / "provenance.json"
    path.write_text(content)
    with pytest.raises(ValueError, match="provenance.json"):
        record_provenance(tmp_path, {"started_utc": "x"})
    assert path.read_text() == content
