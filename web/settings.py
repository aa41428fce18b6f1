"""Server settings: a frozen pydantic model with validators (no module-level instance).

Examples
--------
>>> Settings().host
'127.0.0.1'
>>> Settings(host="0.0.0.0")
Traceback (most recent call last):
...
pydantic_core._pydantic_core.ValidationError: 1 validation error for Settings
  Value error, host: '0.0.0.0' is not a loopback address; a token is required to serve it [type=value_error, ...]
...
"""

from __future__ import annotations

import ipaddress
from pathlib import Path
from typing import Annotated

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

SHIPPED_SCENARIOS = Path(__file__).resolve().parents[1] / "scenarios"


def is_loopback(host: str) -> bool:
    """``True`` for ``localhost`` and addresses in 127.0.0.0/8 or ``::1``.

    Examples
    --------
    >>> [is_loopback(h) for h in ("127.0.0.1", "127.3.2.1", "::1", "localhost", "0.0.0.0", "example.org")]
    [True, True, True, True, False, False]
    """
    if host.strip().lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host.strip().strip("[]")).is_loopback
    except ValueError:
        return False


class Settings(BaseModel):
    """Everything the app needs to know that is not the fleet.

    Parameters
    ----------
    host, port
        Where ``mts-gcs serve`` listens (only used by the CLI and the URL it prints).
    token
        When set, POST/PUT/DELETE need ``Authorization: Bearer <token>``.  Required for a
        non-loopback ``host``.
    scenarios_dir
        Folder of shipped ``*.json`` scenarios (read at start).
    runs_dir
        Where each run writes its run directory (``RUNS_DIR/<scenario>-<n>``).
    live_hz
        WebSocket frame rate (5..50 Hz).
    belief_period_s
        How often the live belief is updated from the reported tracks.
    events_max
        Size of the event ring buffer.
    max_body_bytes
        Larger request bodies are refused with 413.
    max_uploaded_scenarios, max_plan_jobs
        Bounds of the in-memory registries (409 beyond).
    plan_cpu_limit_s
        CPU seconds one planning job may use; past that its process is stopped and the job fails
        with "cpu limit" (:mod:`web.planning`).
    run_figures
        Write the PNG figures of a finished run (slow: a few seconds).
    allowed_origins
        Browser origins (``scheme://host[:port]``) besides the server's own that may send commands
        and open ``/live`` (e.g. a panel behind a proxy that rewrites ``Host``); see
        :class:`web.app.SameOrigin`.
    allowed_hosts
        ``Host`` names besides 127.0.0.1, localhost and [::1] (on the server's port) that are served,
        ``NAME`` (any port) or ``NAME:PORT``; every other ``Host`` gets 400 (DNS rebinding, see
        :class:`web.security.HostAllowList`).  A non-wildcard ``host`` is added by :meth:`served_hosts`.
    docs
        Serve Swagger UI at ``/docs`` (vendored assets); off by default.
    tiles_url
        Optional slippy-map tile URL template (``{z}/{x}/{y}``) the panel's map shows under the layers;
        without it the map draws a plain lat/lon graticule and needs no network at all.
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    host: str = "127.0.0.1"
    port: Annotated[int, Field(ge=0, le=65535)] = 8000
    token: str | None = None
    scenarios_dir: Path = SHIPPED_SCENARIOS
    runs_dir: Path = Path("runs")
    live_hz: Annotated[float, Field(ge=5.0, le=50.0)] = 10.0
    belief_period_s: Annotated[float, Field(gt=0.0, le=60.0)] = 1.0
    events_max: Annotated[int, Field(ge=10, le=1_000_000)] = 2000
    max_body_bytes: Annotated[int, Field(ge=1024)] = 8_000_000
    max_uploaded_scenarios: Annotated[int, Field(ge=1)] = 50
    max_plan_jobs: Annotated[int, Field(ge=1)] = 100
    plan_cpu_limit_s: Annotated[float, Field(gt=0.0, le=86_400.0)] = 600.0
    run_figures: bool = True
    allowed_origins: tuple[str, ...] = ()
    allowed_hosts: tuple[str, ...] = ()
    docs: bool = False
    tiles_url: str | None = None

    def served_hosts(self) -> tuple[str, ...]:
        """``allowed_hosts`` plus ``host`` when it is one address (not 0.0.0.0 / ::), on ``port``.

        Examples
        --------
        >>> Settings(host="10.1.2.3", token="long-enough", port=8080, allowed_hosts=("gcs.lan",)).served_hosts()
        ('gcs.lan', '10.1.2.3:8080')
        """
        out = list(self.allowed_hosts)
        h = self.host.strip().lower()
        if h not in ("0.0.0.0", "::", "[::]", "") and not is_loopback(h):
            name = f"[{h}]" if ":" in h and not h.startswith("[") else h
            out.append(f"{name}:{self.port}" if self.port else name)
        return tuple(out)

    @field_validator("allowed_hosts")
    @classmethod
    def _hosts(cls, v: tuple[str, ...]) -> tuple[str, ...]:
        from web.security import split_host

        out = []
        for i, h in enumerate(v):
            parsed = split_host(h, 0)
            if parsed is None or len(h) > 255:
                raise ValueError(f"allowed_hosts[{i}]: expected NAME or NAME:PORT (no scheme, no path), got {h!r}")
            out.append(h.strip().lower())
        return tuple(out)

    @field_validator("tiles_url")
    @classmethod
    def _tiles(cls, v: str | None) -> str | None:
        if v is None:
            return v
        if not v.startswith(("http://", "https://")) or not all(k in v for k in ("{z}", "{x}", "{y}")) or len(v) > 500:
            raise ValueError("tiles_url: expected an http(s) URL template with {z}, {x} and {y} "
                             f"(e.g. https://tile.openstreetmap.org/{{z}}/{{x}}/{{y}}.png), got {v!r}")
        return v

    @field_validator("token")
    @classmethod
    def _token(cls, v: str | None) -> str | None:
        if v is not None and (not v.strip() or len(v) < 4):
            raise ValueError("token: expected at least 4 non-blank characters")
        return v

    @field_validator("allowed_origins")
    @classmethod
    def _origins(cls, v: tuple[str, ...]) -> tuple[str, ...]:
        out = []
        for i, o in enumerate(v):
            scheme, sep, rest = o.strip().rstrip("/").partition("://")
            if scheme.lower() not in ("http", "https") or not sep or not rest or "/" in rest:
                raise ValueError(f"allowed_origins[{i}]: expected scheme://host[:port] (http or https), got {o!r}")
            out.append(f"{scheme.lower()}://{rest.lower()}")
        return tuple(out)

    @model_validator(mode="after")
    def _host_needs_token(self) -> Settings:
        if not is_loopback(self.host) and self.token is None:
            raise ValueError(f"host: {self.host!r} is not a loopback address; a token is required to serve it")
        return self
