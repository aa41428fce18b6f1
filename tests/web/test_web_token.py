"""The server's token from a file (``--token-file``, mode 600 only) or ``MTS_GCS_TOKEN``, not only argv.

A token on the command line is visible to every user in ``ps``; a file readable by
group or others is refused like ssh refuses an open private key.
"""

from __future__ import annotations

from pathlib import Path

import httpx
import pytest
from webtest_helpers import ServeProcess

from gcs.cli.main import main

TOKEN = "file-s3cret-token"


def _secret_file(tmp_path: Path, text: str, mode: int = 0o600) -> Path:
    p = tmp_path / "token"
    p.write_text(text)
    p.chmod(mode)
    return p


@pytest.mark.parametrize(("text", "mode", "want"), [
    (TOKEN + "\n", 0o644, "readable or writable by group/others (mode 644); expected mode 600"),
    (TOKEN + "\n", 0o620, "(mode 620)"),
    ("\n\n", 0o600, "is empty; expected the token on its first line"),
    ("x" * 5000, 0o600, "5000 bytes, expected a token of at most 4096"),
    (None, 0o600, "cannot read"),
])
def test_token_file_that_is_open_empty_huge_or_missing_is_refused_with_one_line_exit_2(
        tmp_path: Path, text: str | None, mode: int, want: str, capsys: pytest.CaptureFixture[str]) -> None:
    path = _secret_file(tmp_path, text, mode) if text is not None else tmp_path / "missing"
    assert main(["serve", "--token-file", str(path), "--runs-dir", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("mts-gcs: error: --token-file: ") and want in err, err
    assert len(err.strip().splitlines()) == 1


def test_token_and_token_file_are_exclusive(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["serve", "--token", "abcd", "--token-file", str(_secret_file(tmp_path, TOKEN))])
    assert exc.value.code == 2
    assert "not allowed with argument" in capsys.readouterr().err


@pytest.mark.parametrize("how", ["file", "env"])
def test_token_from_a_file_or_the_environment_guards_commands_and_revealing_reads(tmp_path: Path, how: str) -> None:
    args = ("--token-file", str(_secret_file(tmp_path, TOKEN + "\n"))) if how == "file" else ()
    env = {"MTS_GCS_TOKEN": TOKEN} if how == "env" else {"MTS_GCS_TOKEN": ""}
    with ServeProcess(tmp_path / "runs", *args, env=env) as s:
        assert TOKEN not in " ".join(s.cmd)
        assert httpx.get(s.url + "config").json()["auth_required"] is True
        for method, path in (("GET", "run"), ("GET", "scenarios/scenario-2/map"), ("POST", "run/abort")):
            assert httpx.request(method, s.url + path).status_code == 401, path
            r = httpx.request(method, s.url + path, headers={"Authorization": f"Bearer {TOKEN}"})
            assert r.status_code in (200, 409), (path, r.status_code, r.text)


def test_without_any_token_the_loopback_server_is_open(tmp_path: Path) -> None:
    with ServeProcess(tmp_path / "runs", env={"MTS_GCS_TOKEN": "  "}) as s:
        assert httpx.get(s.url + "config").json()["auth_required"] is False
        assert httpx.get(s.url + "run").status_code == 200
