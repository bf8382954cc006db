"""Result folders: atomic writes of JSON, CSV, NPZ and figures; maps to and from files."""

from __future__ import annotations

import io
import json
import os
import tempfile
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from mrslam import __version__
from mrslam.errors import DataError, InputError, OutputError
from mrslam.maps import LandmarkMap


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file and a rename (never a torn file)."""
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    except OSError as exc:
        raise OutputError(f"{path}: cannot write ({exc.strerror or exc})") from None
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; results are ordinary files
        os.replace(tmp, path)
    except BaseException as exc:
        if os.path.exists(tmp):
            os.unlink(tmp)
        if isinstance(exc, OSError) and not isinstance(exc, OutputError):  # e.g. ENOSPC
            raise OutputError(f"{path}: cannot write ({exc.strerror or exc})") from None
        raise


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, Mapping):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _jsonable(obj.tolist())
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.floating | float):
        f = float(obj)
        return f if np.isfinite(f) else None
    return obj


def write_json(path: Path, obj: Any) -> None:
    """Atomic JSON (NaN and infinities become ``null``)."""
    atomic_write_bytes(path, (json.dumps(_jsonable(obj), indent=2) + "\n").encode())


def json_digest(obj: Any) -> str:
    """SHA-256 (hex) of an object's canonical JSON (sorted keys, NaN as ``null``): the same
    before writing with :func:`write_json` and after reading the file back."""
    import hashlib

    text = json.dumps(_jsonable(obj), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def format_rows(rows: NDArray[np.float64], fmt: str, delimiter: str) -> str:
    """The text ``np.savetxt(..., fmt=fmt, delimiter=delimiter)`` writes for a 2-d table, each
    line ending in a newline, formatted in one pass (several times faster than ``savetxt``)."""
    a = np.asarray(rows, dtype=float)
    if a.ndim != 2:
        a = a.reshape(-1, 1)  # (savetxt writes a 1-d array one value a line)
    line = delimiter.join([fmt] * a.shape[1]) + "\n"
    return "".join(map(line.__mod__, map(tuple, a.tolist())))


def write_csv(path: Path, header: list[str], rows: NDArray[np.float64]) -> None:
    """Atomic CSV of a numeric table."""
    text = ",".join(header) + "\n" + format_rows(rows, "%.9g", ",")
    atomic_write_bytes(path, text.encode())


def write_npz(path: Path, **arrays: NDArray[Any]) -> None:
    """Atomic ``.npz``."""
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)  # type: ignore[arg-type]
    atomic_write_bytes(path, buf.getvalue())


def save_figure(fig: Any, path: Path, dpi: int = 150) -> None:
    """Atomic PNG of a matplotlib figure."""
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, bbox_inches="tight")
    atomic_write_bytes(path, buf.getvalue())


def map_to_dict(m: LandmarkMap) -> dict[str, Any]:
    return {
        "schema": "mrslam.landmark_map/1",
        "robot_id": m.robot_id,
        "ids": m.ids.tolist(),
        "means_m": m.means.tolist(),
        "covs_m2": m.covs.tolist(),
        "signatures_m": m.signatures.tolist(),
        "counts": m.counts.tolist(),
        **({} if m.shape_covs is None else {"shape_covs_m2": m.shape_covs.tolist()}),
    }


def map_from_dict(d: Mapping[str, Any], source: str = "<map>") -> LandmarkMap:
    try:
        return LandmarkMap(
            ids=np.asarray(d["ids"], dtype=np.int64),
            means=np.asarray(d["means_m"], dtype=float),
            covs=np.asarray(d["covs_m2"], dtype=float),
            signatures=np.asarray(d["signatures_m"], dtype=float),
            counts=np.asarray(d["counts"], dtype=np.int64),
            robot_id=int(d.get("robot_id", 0)),
            shape_covs=(None if d.get("shape_covs_m2") is None
                        else np.asarray(d["shape_covs_m2"], dtype=float)),
        )
    except KeyError as exc:
        raise DataError(f"{source}: missing field {exc.args[0]!r}") from None
    except (InputError, TypeError, ValueError) as exc:
        raise DataError(f"{source}: {exc}") from None


def write_map(path_stem: Path, m: LandmarkMap) -> None:
    """Write ``<stem>.json`` and ``<stem>.npz``."""
    write_json(path_stem.with_suffix(".json"), map_to_dict(m))
    write_npz(path_stem.with_suffix(".npz"), ids=m.ids, means=m.means, covs=m.covs,
              signatures=m.signatures, counts=m.counts, robot_id=np.array(m.robot_id))


def read_map(path: Path) -> LandmarkMap:
    """Read a map written by :func:`write_map` (``.json`` or ``.npz``)."""
    path = Path(path)
    try:
        if path.suffix == ".npz":
            with np.load(path) as z:
                d = {"ids": z["ids"], "means_m": z["means"], "covs_m2": z["covs"],
                     "signatures_m": z["signatures"], "counts": z["counts"],
                     "robot_id": int(z["robot_id"])}
            return map_from_dict(d, str(path))
        return map_from_dict(json.loads(path.read_text()), str(path))
    except (OSError, ValueError) as exc:
        raise DataError(f"{path}: cannot read map ({exc})") from None


def run_record(config_dump: Mapping[str, Any], command: str) -> dict[str, Any]:
    """What makes a result folder regenerable: version, seed, command."""
    return {"package": "mrslam", "version": __version__, "seed": config_dump.get("seed"),
            "command": command}
