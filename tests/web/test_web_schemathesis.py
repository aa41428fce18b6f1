"""A bounded Schemathesis run (all checks) against a real ``mts-gcs serve``: no 5xx, responses as documented.

The server has a token (from ``--token-file``) and Schemathesis sends it, so the
auth checks (``ignored_auth``, ``missing_required_header``) see 401 without it.
Every check is on: ``not_a_server_error``, status code, content type, headers and
response schema conformance, negative data rejection, positive data acceptance
(with the one documented exception in ``schemathesis.toml``), unsupported
methods and their ``Allow`` header, ...  Five examples per operation and a fixed
seed keep it short (about 500 requests, ~15 s).  The server's RSS is read at the end.
"""

from __future__ import annotations

import re
import shutil
import subprocess
import sys
from pathlib import Path

import httpx
import psutil
from webtest_helpers import ServeProcess

HERE = Path(__file__).resolve().parent
TOKEN = "schemathesis-s3cret"


def test_schemathesis_all_checks_find_no_server_error_and_no_nonconformance(tmp_path: Path) -> None:
    tok = tmp_path / "token"
    tok.write_text(TOKEN + "\n")
    tok.chmod(0o600)
    exe = shutil.which("schemathesis")
    cmd = [exe] if exe else [sys.executable, "-m", "schemathesis.cli"]
    with ServeProcess(tmp_path / "runs", "--token-file", str(tok)) as s:
        out = subprocess.run(
            [*cmd, "--no-color", "--config-file", str(HERE / "schemathesis.toml"), "run", s.url + "openapi.json",
             "--checks", "all", "--max-examples", "5", "--workers", "1", "--seed", "14",
             "--phases", "examples,coverage,fuzzing", "--request-timeout", "30",
             "-H", f"Authorization: Bearer {TOKEN}", "--report-dir", str(tmp_path / "report")],
            capture_output=True, text=True, timeout=300, cwd=tmp_path)
        rss_b = psutil.Process(s.pid).memory_info().rss
        spec = httpx.get(s.url + "openapi.json").json()
        alive = s.proc.poll() is None
    text = out.stdout + out.stderr
    assert out.returncode == 0, text[-6000:]
    m = re.search(r"(\d+) generated, (\d+) passed", text)
    assert m is not None and int(m.group(1)) >= 200 and m.group(1) == m.group(2), text[-3000:]
    n_ops = sum(len(item) for item in spec["paths"].values())
    assert f"Tested: {n_ops}" in text, (n_ops, text[-3000:])
    assert alive and rss_b < 500 * 2**20, f"server alive {alive}, RSS {rss_b / 2**20:.0f} MB"
