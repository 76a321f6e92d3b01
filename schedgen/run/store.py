"""The resume store: finished chunks of a run, one data-only file each, checksummed and tagged.

A chunk file ``FILE.h5.partial/chunk_NNNNNN.npz`` is a NumPy ``.npz`` archive read with
``allow_pickle=False`` -- no pickle, no object arrays, nothing that can run code:

- ``meta``: UTF-8 JSON (as uint8) with ``format`` = ``schedgen-chunk``, ``version``, the work
  ``tag`` and the ``tree``: the chunk's result as nested records whose leaves are JSON numbers,
  strings, or references to the arrays below. Records may only be dataclasses defined in
  ``schedgen`` (checked before anything is built);
- the arrays the tree refers to (``a0``, ``a1``, ...), packed: the numeric ones of each dtype
  end to end in one 1-D member ``pK`` (a chunk holds ~130 arrays, and an archive member costs
  ~90 us to write), found through ``meta``'s ``packed`` table ``{name: [member, offset,
  shape]}``; strings as fixed-width unicode arrays, one member each;
- ``sha256``: the digest of ``meta`` and of every member's name, dtype, shape and bytes.

A file whose digest does not match, that cannot be read, or whose content is not a valid chunk
is *damaged*: it is ignored, the chunk is recomputed and a note says so. The tag
(:func:`work_tag`) is a digest of everything the result depends on: the config text, the
schedgen version, the stages and chunk size, and the source of the model module (a user model
edited between an interruption and ``--resume`` is never mixed with the old one's results).
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib
import importlib.util
import io
import json
from pathlib import Path
from typing import Any

import numpy as np

from schedgen import __version__
from schedgen.errors import SchedgenError
from schedgen.run.chunks import Chunk, ChunkResult

__all__ = ["ChunkStore", "check_fits", "work_tag", "model_source_digest", "encode", "decode", "STORE_FORMAT", "STORE_VERSION", "BASE_BYTES"]

STORE_FORMAT = "schedgen-chunk"
STORE_VERSION = 3  # 3: numeric arrays packed by dtype
#: Bytes of a chunk file beyond its per-point data (the JSON tree, names, array headers).
BASE_BYTES = 4_000_000
_SUFFIX = ".npz"


class DamagedChunk(Exception):
    """A chunk file that is unreadable, fails its checksum or does not hold a valid chunk."""


# --------------------------------------------------------------------------- the work tag


def model_source_digest(model_name: str, base_dir: Path) -> str:
    """sha256 of the files the model is read from ('' if none is found): a built-in model's
    module, a user model's ``.py`` or module source, a JSBSim aircraft and its engine and thruster
    files (:func:`schedgen.models.model_files`), so an edit between Ctrl-C and ``--resume``
    never reuses chunks of the old model."""
    from schedgen.models import BUILTIN, model_files

    if model_name in BUILTIN:
        try:
            spec = importlib.util.find_spec(BUILTIN[model_name].rpartition(":")[0])
        except (ImportError, ValueError):
            spec = None
        files = [Path(spec.origin)] if spec is not None and spec.origin else []
    else:
        files = model_files(model_name, Path(base_dir))
    h = hashlib.sha256()
    try:
        for path in files:
            h.update(str(path.name).encode() + b"\0" + path.read_bytes())
    except OSError:
        return ""
    return h.hexdigest() if files else ""


def work_tag(config: Any, stages: tuple[str, ...], chunk_points: int) -> str:
    """Digest of everything a chunk result depends on (see the module docstring)."""
    parts = {
        "config_sha256": config.sha256,
        "schedgen_version": __version__,
        "stages": list(stages),
        "chunk_points": int(chunk_points),
        "model_source_sha256": model_source_digest(config.model_name, config.base_dir),
    }
    return hashlib.sha256(json.dumps(parts, sort_keys=True).encode()).hexdigest()


# --------------------------------------------------------------------------- data-only codec


#: Leaf types a list may hold to be stored as it is (exact types: ``np.float64`` is not one).
_PLAIN = frozenset({str, int, float, bool, type(None)})


def encode(obj: Any, arrays: dict[str, np.ndarray]) -> Any:
    """``obj`` as a JSON-able tree; numeric and string arrays go into ``arrays``."""
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        cls = type(obj)
        if not cls.__module__.startswith("schedgen."):
            raise TypeError(f"resume store: cannot store a {cls.__module__}.{cls.__qualname__}")
        return {"$dc": f"{cls.__module__}:{cls.__qualname__}",
                "fields": {f.name: encode(getattr(obj, f.name), arrays) for f in dataclasses.fields(obj) if f.init}}
    if isinstance(obj, np.ndarray):
        key = f"a{len(arrays)}"
        if obj.dtype.kind in "biufc":
            arrays[key] = obj
            return {"$a": key}
        if obj.dtype.kind in "OUS":
            flat = [s.decode() if isinstance(s, bytes) else s for s in obj.ravel().tolist()]
            if not all(isinstance(s, str) for s in flat):
                raise TypeError("resume store: object array holds non-strings")
            arrays[key] = np.array(flat, dtype=str).reshape(obj.shape) if flat else np.zeros(obj.shape, dtype="U1")
            return {"$s": key}
        raise TypeError(f"resume store: cannot store an array of dtype {obj.dtype}")
    if isinstance(obj, np.generic):
        return {"$np": obj.dtype.str, "v": obj.item() if obj.dtype.kind != "c" else [obj.real.item(), obj.imag.item()]}
    if isinstance(obj, (bool, int, float, str)) or obj is None:
        return obj
    if isinstance(obj, tuple):
        return {"$tuple": [encode(v, arrays) for v in obj]}
    if isinstance(obj, list):
        if all(type(v) in _PLAIN for v in obj):  # (reasons, methods: the tree as it is)
            return obj
        return [encode(v, arrays) for v in obj]
    if isinstance(obj, dict):
        return {"$dict": [[k, encode(v, arrays)] for k, v in obj.items()]}
    if isinstance(obj, Path):
        return {"$path": str(obj)}
    raise TypeError(f"resume store: cannot store a {type(obj).__name__}")


def _record_class(ref: str) -> type:
    module, _, name = ref.partition(":")
    if not module.startswith("schedgen.") or not name.isidentifier():
        raise DamagedChunk(f"record type '{ref}' is not a schedgen type")
    cls = getattr(importlib.import_module(module), name, None)
    if not (isinstance(cls, type) and dataclasses.is_dataclass(cls)):
        raise DamagedChunk(f"record type '{ref}' is not a schedgen record")
    return cls


def decode(node: Any, arrays: Any) -> Any:
    """Inverse of :func:`encode` (raises :class:`DamagedChunk` on anything unexpected)."""
    if isinstance(node, list):
        return [decode(v, arrays) for v in node]
    if not isinstance(node, dict):
        if isinstance(node, (bool, int, float, str)) or node is None:
            return node
        raise DamagedChunk(f"unexpected {type(node).__name__} in the tree")
    if "$a" in node or "$s" in node:
        arr = arrays[node.get("$a", node.get("$s"))]
        return arr.astype(object) if "$s" in node else arr
    if "$dc" in node:
        cls = _record_class(str(node["$dc"]))
        fields = node.get("fields")
        if not isinstance(fields, dict) or set(fields) != {f.name for f in dataclasses.fields(cls) if f.init}:
            raise DamagedChunk(f"record {cls.__name__} has other fields than expected")
        return cls(**{k: decode(v, arrays) for k, v in fields.items()})
    if "$np" in node:
        dt = np.dtype(str(node["$np"]))
        if dt.kind not in "biufc":
            raise DamagedChunk(f"scalar of dtype {dt}")
        v = node["v"]
        return dt.type(complex(*v) if dt.kind == "c" else v)
    if "$tuple" in node:
        return tuple(decode(v, arrays) for v in node["$tuple"])
    if "$dict" in node:
        return {str(k): decode(v, arrays) for k, v in node["$dict"]}
    if "$path" in node:
        return Path(str(node["$path"]))
    raise DamagedChunk("unknown node in the tree")


def _digest(meta: bytes, arrays: dict[str, np.ndarray]) -> str:
    h = hashlib.sha256(meta)
    for key in sorted(arrays):
        a = np.ascontiguousarray(arrays[key])
        h.update(f"{key}|{a.dtype.str}|{a.shape}|".encode())
        h.update(a.tobytes())
    return h.hexdigest()


def _pack(arrays: dict[str, np.ndarray]) -> tuple[dict[str, np.ndarray], dict[str, list[Any]]]:
    """The archive's members and the ``packed`` table: numeric arrays of one dtype end to end
    in one member (in the order they were met), strings as they are."""
    members: dict[str, np.ndarray] = {}
    table: dict[str, list[Any]] = {}
    groups: dict[str, list[np.ndarray]] = {}
    sizes: dict[str, int] = {}
    for key, a in arrays.items():
        if a.dtype.kind not in "biufc":
            members[key] = a
            continue
        dt = a.dtype.str
        if dt not in groups:
            groups[dt], sizes[dt] = [], 0
        table[key] = [f"p{list(groups).index(dt)}", sizes[dt], list(a.shape)]
        groups[dt].append(a.ravel())
        sizes[dt] += a.size
    for k, parts in enumerate(groups.values()):
        members[f"p{k}"] = np.concatenate(parts)
    return members, table


def _unpack(members: dict[str, np.ndarray], table: Any) -> dict[str, np.ndarray]:
    """The arrays of :func:`_pack`'s table (raises :class:`DamagedChunk` on an entry that does
    not fit its member)."""
    if not isinstance(table, dict):
        raise DamagedChunk("its packed table is not a table")
    arrays = {k: v for k, v in members.items() if not k.startswith("p")}
    for key, entry in table.items():
        if not (isinstance(entry, list) and len(entry) == 3 and isinstance(entry[0], str)
                and isinstance(entry[1], int) and isinstance(entry[2], list)
                and all(isinstance(d, int) and d >= 0 for d in entry[2])):
            raise DamagedChunk(f"packed entry {key!r} is not [member, offset, shape]")
        name, offset, shape = entry
        flat = members.get(name)
        count = int(np.prod(shape, dtype=np.int64)) if shape else 1
        if flat is None or flat.ndim != 1 or flat.dtype.kind not in "biufc" or not 0 <= offset <= flat.size - count:
            raise DamagedChunk(f"packed entry {key!r} does not fit its member {name!r}")
        arrays[key] = flat[offset : offset + count].reshape(shape)
    return arrays


def dumps(result: ChunkResult, tag: str) -> bytes:
    """The bytes of one chunk file."""
    arrays: dict[str, np.ndarray] = {}
    tree = encode(result, arrays)
    members, table = _pack(arrays)
    meta = json.dumps({"format": STORE_FORMAT, "version": STORE_VERSION, "tag": tag, "packed": table,
                       "tree": tree}).encode()
    buf = io.BytesIO()
    np.savez(buf, meta=np.frombuffer(meta, dtype=np.uint8),
             sha256=np.frombuffer(_digest(meta, members).encode(), dtype=np.uint8), **members)
    return buf.getvalue()


def _check_members(data: bytes) -> None:
    """Refuse, before anything is decompressed or allocated, an archive that could make a small
    file cost much memory: :func:`dumps` stores every member uncompressed, so a compressed member
    (a compression bomb), members declaring more bytes than the file holds, or an ``.npy`` header
    declaring more array data than its member holds is not a chunk of ours."""
    import zipfile

    try:
        with zipfile.ZipFile(io.BytesIO(data)) as z:
            infos = z.infolist()
            if any(i.compress_type != zipfile.ZIP_STORED for i in infos):
                raise DamagedChunk("holds a compressed member (schedgen stores chunks uncompressed)")
            if sum(i.file_size for i in infos) > len(data):
                raise DamagedChunk("its members declare more bytes than the file holds")
            for info in infos:
                with z.open(info) as fp:
                    version = np.lib.format.read_magic(fp)
                    read = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
                    shape, _, dtype = read(fp)
                if dtype.hasobject or int(np.prod(shape, dtype=object)) * dtype.itemsize > info.file_size:
                    raise DamagedChunk(f"member {info.filename!r} declares {shape} {dtype} values, more than it holds")
    except DamagedChunk:
        raise
    except Exception as exc:  # noqa: BLE001 - zip and npy-header errors of a damaged file
        raise DamagedChunk(f"unreadable ({type(exc).__name__})") from None


def loads(data: bytes) -> tuple[str, ChunkResult]:
    """``(tag, result)`` from the bytes of a chunk file; :class:`DamagedChunk` if anything is off."""
    _check_members(data)
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as z:
            members = {k: z[k] for k in z.files}
    except Exception as exc:  # noqa: BLE001 - zip, zlib and format errors of a damaged file
        raise DamagedChunk(f"unreadable ({type(exc).__name__})") from None
    meta_arr, sha_arr = members.pop("meta", None), members.pop("sha256", None)
    if meta_arr is None or sha_arr is None or meta_arr.dtype != np.uint8 or sha_arr.dtype != np.uint8:
        raise DamagedChunk("not a schedgen chunk file")
    meta = meta_arr.tobytes()
    if _digest(meta, members) != sha_arr.tobytes().decode("ascii", "replace"):
        raise DamagedChunk("checksum mismatch")
    try:
        head = json.loads(meta)
        if head.get("format") != STORE_FORMAT or head.get("version") != STORE_VERSION:
            raise DamagedChunk(f"format {head.get('format')!r} version {head.get('version')!r}")
        result = decode(head["tree"], _unpack(members, head.get("packed")))
    except DamagedChunk:
        raise
    except Exception as exc:  # noqa: BLE001 - a well-formed archive with a bad tree
        raise DamagedChunk(f"invalid content ({type(exc).__name__}: {exc})") from None
    if not isinstance(result, ChunkResult):
        raise DamagedChunk("does not hold a chunk result")
    return str(head.get("tag")), result


# --------------------------------------------------------------------------- fit to the run


def check_fits(result: ChunkResult, config: Any, chunk: Chunk, stages: tuple[str, ...]) -> None:
    """Raise :class:`DamagedChunk` unless a loaded chunk is one this run could have computed.

    The digest detects damage, not forgery: a file with the right name, tag and digest can still
    hold another grid's breakpoints, the states of another model, loops the config does not have,
    arrays of other shapes or dtypes, NaN where a value is required. Each of those is refused here,
    before the chunk is merged into anything (the whole-file and the streamed writers alike): the
    labels against the run's config and model, then the values as every reader checks a schedule,
    on the chunk written alone as a one-chunk schedule (in memory).
    """
    from schedgen.run.chunks import _model

    if result.config_sha256 != config.sha256:
        raise DamagedChunk("computed for another config (its config_sha256 differs)")
    env = result.env
    want = [(config.axes[0].name, config.axes[0].values[slice(*chunk.rows)]), (config.axes[1].name, config.axes[1].values)]
    got = list(env.axes) if isinstance(env.axes, (list, tuple)) else []
    if len(got) != 2 or any(
            len(g) != 3 or g[0] != name or np.shape(g[1]) != np.shape(v)
            or not np.array_equal(np.asarray(g[1], dtype=float), v) for g, (name, v) in zip(got, want)):
        raise DamagedChunk("its breakpoints are not this grid's rows")
    model = _model(config, chunk.combo)
    for what in ("states", "inputs", "outputs"):
        if list(getattr(env, what)) != list(getattr(model, what)):
            raise DamagedChunk(f"its {what} {list(getattr(env, what))[:6]} are not the model's")
    loops = list(config.design) if "design" in stages else []
    if [getattr(getattr(d, "result", None), "name", None) for d in result.designs] != [lp.name for lp in loops]:
        raise DamagedChunk(f"its loops are not the config's {[lp.name for lp in loops]}")
    for d, lp in zip(result.designs, loops):
        r = d.result
        if (list(r.loop_states), list(r.loop_inputs), list(r.loop_outputs)) != (list(lp.states), list(lp.inputs), list(lp.outputs)):
            raise DamagedChunk(f"its loop '{lp.name}' has other states, inputs or outputs than the config's")
    margin_loops = [lp.name for lp in loops] if "margins" in stages else []
    if len(result.margins) != len(margin_loops):  # one per loop, in the loops' order
        raise DamagedChunk(f"it holds {len(result.margins)} margin results, expected one per loop {margin_loops}")
    _check_values(result, config.margins)


def _check_values(result: ChunkResult, spec: Any) -> None:
    """The chunk written alone into an in-memory schedule and validated as every reader does
    (shapes by labels, float dtypes, flags 0/1, finite and bounded values where required)."""
    import h5py

    from schedgen.analysis.margins.results import FIELDS as MARGIN_FIELDS
    from schedgen.design import CONTROL_LAW
    from schedgen.schedule import file as schedule
    from schedgen.schedule.validate import validate_schedule

    try:
        with h5py.File(io.BytesIO(), "w") as f:
            schedule.write_envelope(f, result.env)
            if result.designs:
                schedule.write_design(f, result.env, result.designs, CONTROL_LAW)
            if result.margins:
                schedule.write_margins(f, result.env, result.designs, result.margins, spec, MARGIN_FIELDS)
            grid = validate_schedule(f, "chunk")
            for name in f.get("design", {}):  # the adaptive tables, as the lookup reads them
                schedule.read_adaptive(f["design"][name], grid, f"/design/{name}")
    except SchedgenError as exc:
        text = str(exc).replace("schedule: 'chunk' ", "").split("; the file is damaged")[0]
        raise DamagedChunk(f"its results are not a valid schedule: {text}") from None
    except Exception as exc:  # noqa: BLE001 - a forged value the writers cannot even store
        raise DamagedChunk(f"its results cannot be written ({type(exc).__name__}: {' '.join(str(exc).split())[:200]})") from None


# --------------------------------------------------------------------------- the store


class ChunkStore:
    """Finished chunks of one run, one checksummed data-only file each (module docstring).

    Parameters
    ----------
    directory : Path
        Where the chunk files live (created on first save).
    tag : str
        Identifies the work (:func:`work_tag`). Files with another tag are not reused.
    max_bytes_per_point : float, optional
        Bound on a chunk file's size per grid point (plus :data:`BASE_BYTES`): a larger file is
        damaged and not read into memory (default: no bound).

    Attributes
    ----------
    damaged : list of str
        ``"chunk_000003.npz: checksum mismatch"`` for every damaged file met by :meth:`load`.
    stale : int
        Files from other work (another config, model source, schedgen version or chunk size) met by :meth:`load`.
    """

    def __init__(self, directory: Path, tag: str, max_bytes_per_point: float | None = None) -> None:
        self.directory, self.tag = Path(directory), tag
        self.max_bytes_per_point = max_bytes_per_point
        self.damaged: list[str] = []
        self.stale = 0

    def _path(self, chunk: Chunk) -> Path:
        return self.directory / f"chunk_{chunk.index:06d}{_SUFFIX}"

    def load(self, chunk: Chunk, shape: tuple[int, ...] | None = None, config: Any = None,
             stages: tuple[str, ...] = ("trim", "design", "margins")) -> ChunkResult | None:
        """The saved result of ``chunk`` (on a grid of ``shape``), or None if absent, damaged or
        from other work. With the run's ``config`` (and ``stages``), a chunk that does not fit the
        run (:func:`check_fits`) is damaged too."""
        path = self._path(chunk)
        limit = None
        if self.max_bytes_per_point is not None and shape is not None:
            limit = int(BASE_BYTES + len(chunk.points(shape)) * self.max_bytes_per_point)
        if not path.exists() and not path.is_symlink():
            return None
        try:
            if not path.is_file():  # a FIFO would block the read, /dev/zero never end it
                raise DamagedChunk("not a regular file")
            try:
                with path.open("rb") as fh:
                    data = fh.read() if limit is None else fh.read(limit + 1)  # never more than a chunk can hold
            except OSError as exc:
                raise DamagedChunk(f"unreadable ({exc.strerror or type(exc).__name__})") from None
            if limit is not None and len(data) > limit:
                raise DamagedChunk(f"larger than the {limit:,} bytes a chunk of {len(chunk.points(shape))} points can hold")
            tag, result = loads(data)
            if tag == self.tag and result.chunk != chunk:
                raise DamagedChunk(f"holds chunk {result.chunk.index}, not {chunk.index}")
            if tag == self.tag and shape is not None:
                rows = chunk.rows[1] - chunk.rows[0]
                if not np.array_equal(result.points, chunk.points(shape)) or \
                        np.shape(result.env.feasible) != (rows, shape[1]):
                    raise DamagedChunk("its points or array shapes do not match the chunk")
            if tag == self.tag and config is not None:
                try:
                    check_fits(result, config, chunk, stages)
                except DamagedChunk:
                    raise
                except Exception as exc:  # noqa: BLE001 - a forged tree of other types (an int for env ...)
                    raise DamagedChunk(f"does not hold a chunk result of this run ({type(exc).__name__}: "
                                       f"{' '.join(str(exc).split())[:200]})") from None
        except DamagedChunk as exc:
            self.damaged.append(f"{path.name}: {exc}")
            return None
        if tag != self.tag:
            self.stale += 1
            return None
        return result

    def save(self, result: ChunkResult) -> None:
        """Write one chunk atomically."""
        from schedgen.errors import OutputError
        from schedgen.safe_io import atomic_bytes

        data = dumps(result, self.tag)
        try:
            self.directory.mkdir(parents=True, exist_ok=True)
            # not flushed to disk: a chunk left empty or cut by a power cut fails its checksum and
            # is recomputed (load), and the rename keeps a half-written file from any process
            atomic_bytes(self._path(result.chunk), data, what="resume store", durable=False)
        except (OSError, OutputError) as exc:
            cause = str(exc).split(": ", 1)[-1] if isinstance(exc, OutputError) else (exc.strerror or str(exc))
            raise SchedgenError(
                f"output: cannot save finished work in '{self.directory}': {cause}; "
                "the chunks saved so far are kept: free space and run again with --resume"
            ) from None

    def check_writable(self) -> None:
        """Raise :class:`~schedgen.errors.OutputError` unless chunk files can be saved (checked by
        mode bits, so for root too)."""
        from schedgen.safe_io import check_output

        if self.directory.exists() and not self.directory.is_dir():
            from schedgen.errors import OutputError

            raise OutputError(f"resume store: '{self.directory}' exists and is not a directory; remove it or "
                              "choose another output name")
        probe = self.directory / "chunk_000000.npz" if self.directory.is_dir() else self.directory
        check_output(probe, what="resume store")

    def count(self) -> int:
        """Number of chunk files present."""
        return len(list(self.directory.glob(f"chunk_*{_SUFFIX}"))) if self.directory.is_dir() else 0

    def notes(self) -> list[str]:
        """One line per kind of chunk file that was not reused (for the CLI)."""
        out = []
        if self.damaged:
            more = f" and {len(self.damaged) - 1} more" if len(self.damaged) > 1 else ""
            out.append(f"note: {len(self.damaged)} damaged chunk file(s) in '{self.directory}' were recomputed "
                       f"({self.damaged[0]}{more})")
        if self.stale:
            out.append(f"note: {self.stale} chunk file(s) in '{self.directory}' came from other work (another config, "
                       "model source, schedgen version or --chunk-points) and were recomputed")
        return out

    def clear(self) -> None:
        """Remove the chunk files (and temporary files of interrupted saves), then the directory
        if that left it empty: a directory of that name holding anything else is not schedgen's
        to delete (a user's ``results.h5.partial/`` of notes survives ``run -o results.h5``)."""
        if self.directory.is_symlink() or not self.directory.is_dir():
            return
        for pattern in (f"chunk_*{_SUFFIX}", f".chunk_*.tmp{_SUFFIX}"):
            for path in self.directory.glob(pattern):
                try:
                    path.unlink()
                except OSError:
                    pass
        try:
            self.directory.rmdir()
        except OSError:  # not empty: the user's files stay
            pass

