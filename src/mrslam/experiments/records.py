"""The reproduction's run records: their schema and the digest that tells an edited file."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from mrslam.io.results import json_digest

RUN_SCHEMA = "mrslam.reproduce.run/2"


def record_digest(rec: Mapping[str, Any]) -> str:
    """The digest a run file carries: SHA-256 of its canonical JSON without ``digest``."""
    return json_digest({k: v for k, v in rec.items() if k != "digest"})


def valid_record(rec: Any) -> bool:
    """A record of this schema whose digest matches its content (an edited file does not)."""
    return (isinstance(rec, dict) and rec.get("schema") == RUN_SCHEMA
            and rec.get("digest") == record_digest(rec))
