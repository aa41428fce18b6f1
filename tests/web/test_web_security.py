"""Host allow-list (DNS rebinding), security headers, no inline script, /docs from vendored assets, 413 streamed.

Every test talks to a real uvicorn on 127.0.0.1 over a raw socket or
``http.client``, so the ``Host`` header is exactly what a browser of a rebound
DNS name would send.
"""

from __future__ import annotations

import http.client
import json
import re
import socket
from collections.abc import Iterator
from pathlib import Path

import pytest
from webtest_helpers import LiveServer, post_chunked

from web.fleet import SitlFleetProvider
from web.settings import Settings

STATIC = Path(__file__).resolve().parents[2] / "web" / "static"
SECURITY_HEADERS = ("content-security-policy", "x-content-type-options", "x-frame-options", "referrer-policy")


@pytest.fixture(scope="module")
def srv(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    st = Settings(runs_dir=tmp_path_factory.mktemp("runs"), run_figures=False, allowed_hosts=("gcs.lan",),
                  max_body_bytes=100_000)
    with LiveServer(st, SitlFleetProvider(speedup=50.0)) as s:
        yield s


def request(srv: LiveServer, method: str, path: str, host: str | None = None, body: bytes | None = None,
            headers: dict[str, str] | None = None) -> tuple[int, dict[str, str], bytes]:
    conn = http.client.HTTPConnection("127.0.0.1", srv.port, timeout=30)
    try:
        conn.putrequest(method, path, skip_host=True, skip_accept_encoding=True)
        conn.putheader("Host", host if host is not None else f"127.0.0.1:{srv.port}")
        for k, v in (headers or {}).items():
            conn.putheader(k, v)
        if body is not None:
            conn.putheader("Content-Length", str(len(body)))
        conn.endheaders(body)
        r = conn.getresponse()
        return r.status, {k.lower(): v for k, v in r.getheaders()}, r.read()
    finally:
        conn.close()


def assert_security_headers(headers: dict[str, str]) -> None:
    missing = [h for h in SECURITY_HEADERS if h not in headers]
    assert not missing, f"missing {missing} in {headers}"
    csp = headers["content-security-policy"]
    assert "script-src 'self'" in csp and "unsafe-inline" not in csp and "frame-ancestors 'none'" in csp, csp
    assert headers["x-content-type-options"] == "nosniff"
    assert headers["x-frame-options"] == "DENY"
    assert headers["referrer-policy"] == "no-referrer"


def test_dns_rebinding_host_is_refused_before_the_origin_rule(srv: LiveServer) -> None:
    evil = f"evil.example:{srv.port}"
    # the rebound page's requests: Host and Origin agree, so only the Host rule can refuse them
    for method, path in (("POST", "/run/abort"), ("GET", "/run"), ("GET", "/scenarios"), ("GET", "/")):
        st, hdr, body = request(srv, method, path, host=evil, headers={"Origin": f"http://{evil}"})
        assert st == 400, (method, path, st, body)
        detail = json.loads(body)["detail"]
        assert isinstance(detail, str) and "\n" not in detail and "evil.example" in detail, detail
        assert_security_headers(hdr)
    # the loopback names on the server's port, and --allowed-host, are served
    for host in (f"127.0.0.1:{srv.port}", f"localhost:{srv.port}", f"[::1]:{srv.port}", "gcs.lan", "gcs.lan:1"):
        st, _, body = request(srv, "GET", "/health", host=host)
        assert st == 200, (host, st, body)
    # the right name on another port (another service's page), an empty or odd Host: refused
    for host in (f"localhost:{srv.port + 1}", "localhost", "", "a b", "127.0.0.1:x", "evil.example"):
        st, _, _ = request(srv, "GET", "/health", host=host)
        assert st == 400, host


def test_dns_rebinding_websocket_handshake_is_refused(srv: LiveServer) -> None:
    def handshake(host: str) -> bytes:
        with socket.create_connection(("127.0.0.1", srv.port), timeout=10) as s:
            s.sendall((f"GET /live HTTP/1.1\r\nHost: {host}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
                       "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n"
                       f"Origin: http://{host}\r\n\r\n").encode())
            return s.recv(4096).split(b"\r\n", 1)[0]

    assert b" 101 " in handshake(f"127.0.0.1:{srv.port}")
    assert b" 403 " in handshake(f"evil.example:{srv.port}")


def test_security_headers_on_static_api_and_error_responses(srv: LiveServer) -> None:
    cases = {
        ("GET", "/"): 200, ("GET", "/static/app.js"): 200, ("GET", "/static/vendor/leaflet/leaflet.css"): 200,
        ("GET", "/config"): 200, ("GET", "/openapi.json"): 200, ("GET", "/scenarios/nope"): 404,
        ("GET", "/no/such/route"): 404, ("POST", "/run/abort"): 409, ("GET", "/events?limit=0"): 422,
    }
    for (method, path), want in cases.items():
        st, hdr, body = request(srv, method, path, body=b"" if method == "POST" else None)
        assert st == want, (method, path, st, body[:200])
        assert_security_headers(hdr)
    st, hdr, _ = request(srv, "POST", "/scenarios", body=b"x" * 200_000, headers={"Content-Type": "application/json"})
    assert st == 413
    assert_security_headers(hdr)
    st, hdr, _ = request(srv, "POST", "/scenarios", body=b"\xff\xfe", headers={"Content-Type": "application/json"})
    assert st == 422
    assert_security_headers(hdr)


def test_panel_and_docs_pages_have_no_inline_script_style_or_handlers() -> None:
    for page in ("index.html", "docs.html"):
        html = (STATIC / page).read_text()
        scripts = re.findall(r"<script\b([^>]*)>(.*?)</script>", html, flags=re.S | re.I)
        assert scripts and all("src=" in attrs and not body.strip() for attrs, body in scripts), page
        assert not re.search(r"<style\b", html, flags=re.I), page
        assert not re.search(r"\son[a-z]+\s*=", html, flags=re.I), page
        assert not re.search(r"\sstyle\s*=", html, flags=re.I), page
        assert "//" not in "".join(re.findall(r"(?:src|href)=\"([^\"]*)\"", html)), f"{page}: an external asset"
    for js in ("app.js", "map.js", "docs.js"):
        text = (STATIC / js).read_text()
        assert not re.search(r"style=\\?\"", text), f"{js} writes a style attribute (blocked by the CSP)"
        assert not re.search(r"\bon[a-z]+=\\?\"", text), f"{js} writes an inline handler"


def test_docs_are_off_by_default_and_served_from_vendored_assets_with_docs(srv: LiveServer, tmp_path: Path) -> None:
    st, _, _ = request(srv, "GET", "/docs")
    assert st == 404
    st, _, _ = request(srv, "GET", "/redoc")
    assert st == 404
    with LiveServer(Settings(runs_dir=tmp_path, run_figures=False, docs=True), SitlFleetProvider(speedup=50.0)) as d:
        st, hdr, body = request(d, "GET", "/docs")
        assert st == 200 and b"/static/vendor/swagger-ui/swagger-ui-bundle.js" in body
        assert not re.search(rb"(?:src|href)=\"(?:https?:)?//", body), "docs.html loads something from elsewhere"
        assert_security_headers(hdr)
        for asset in ("swagger-ui-bundle.js", "swagger-ui.css"):
            st, hdr, body = request(d, "GET", f"/static/vendor/swagger-ui/{asset}")
            assert st == 200 and len(body) > 100_000, asset
            assert hdr["x-content-type-options"] == "nosniff"


def test_chunked_50_mb_body_gets_413_while_streaming(srv: LiveServer) -> None:
    """A chunked body has no Content-Length: the bytes are counted as they arrive (the limit here: 100 kB)."""
    st, got, sent = post_chunked(srv.port, 50_000_000)
    assert st == 413, got[:300]
    assert b"expected at most 100000 bytes" in got
    assert sent < 50_000_000, "the server read the whole 50 MB before answering"


def test_openapi_documents_the_bearer_scheme_and_every_error_status(srv: LiveServer) -> None:
    st, _, body = request(srv, "GET", "/openapi.json")
    spec = json.loads(body)
    assert spec["components"]["securitySchemes"]["bearer"] == {
        "type": "http", "scheme": "bearer", "description": spec["components"]["securitySchemes"]["bearer"]["description"]}
    ops = {(m, p): op for p, item in spec["paths"].items() for m, op in item.items()}
    for (method, path), op in ops.items():
        codes = set(op["responses"])
        assert {"400", "422"} <= codes, (method, path, codes)
        if method != "get":
            assert {"401", "403", "413"} <= codes and op["security"] == [{"bearer": []}], (method, path, codes)
        if "{" in path:
            assert "404" in codes, (method, path)
    assert "409" in ops[("post", "/run")]["responses"] and "504" in ops[("post", "/run/abort")]["responses"]
    for revealing in ("/run", "/plans/{plan_id}", "/scenarios/{scenario_id}/map", "/belief", "/events", "/vehicles"):
        assert ops[("get", revealing)]["security"] == [{"bearer": []}], revealing
    for public in ("/config", "/health", "/scenarios"):
        assert "security" not in ops[("get", public)] and "401" not in ops[("get", public)]["responses"], public
