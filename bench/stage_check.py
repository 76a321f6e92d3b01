"""Design and margins stages alone, on cached trims: their time, and their results against a saved run.

Usage::

    python bench/stage_check.py --save ref.npz          # run design + margins, store every array
    python bench/stage_check.py --compare ref.npz       # run again and compare (relative, NaN pattern)
    python bench/stage_check.py --time 5                # min-of-5 seconds of each stage (CPU)

The trims (F-16 40 x 40 in the pipeline's chunks of whole altitude rows, and configs/aerosonde.toml)
are computed once and pickled into ``--cache`` (default /tmp). ``--split`` also runs every chunk
again in two halves and requires bit-identical results (a point's numbers must not depend on
which points share its batch). Set SCHEDGEN_COMPILE=0 to compare without the compiled margins
kernel. BLAS runs on one thread, as in the pipeline.
"""

from __future__ import annotations

import argparse
import dataclasses
import pickle
import sys
import time
import zlib
from pathlib import Path

import numpy as np

from _configs import ROOT, f16_grid  # noqa: E402 - bench/ is on sys.path when run as a script


def envs(cache: Path) -> dict[str, tuple]:
    """``name -> (config, [chunk envelopes])`` for the F-16 40 x 40 grid and the Aerosonde config."""
    from schedgen.run import pipeline
    from schedgen.run.chunks import compute_chunk, plan_chunks

    out = {}
    for name, text in (("f16_40", f16_grid(40)), ("aerosonde", (ROOT / "configs" / "aerosonde.toml").read_text())):
        cfg = pipeline.parse_config(text, base_dir=ROOT / "configs")
        f = cache / f"stage_check_{name}_{cfg.sha256[:12]}.pkl"
        if f.exists():
            chunk_envs = pickle.loads(f.read_bytes())
        else:
            chunk_envs = [compute_chunk(cfg, c, ("trim",)).env for c in plan_chunks(cfg)]
            f.write_bytes(pickle.dumps(chunk_envs))
        out[name] = (cfg, chunk_envs)
    return out


def half(env, rows: slice):
    """The envelope restricted to some altitude rows."""
    def cut(a):
        return a[rows] if isinstance(a, np.ndarray) and a.ndim >= 1 and a.shape[0] == env.feasible.shape[0] else a
    fields = {f.name: getattr(env, f.name) for f in dataclasses.fields(env)}
    fields = {k: cut(v) for k, v in fields.items()}
    ax = env.axes
    fields["axes"] = [(ax[0][0], ax[0][1][rows], ax[0][2])] + list(ax[1:])
    return type(env)(**fields)


def arrays(designs, margins) -> dict[str, np.ndarray]:
    """Every numeric result array of the design (baseline and adaptive) and margins stages."""
    out = {}
    for d, m in zip(designs, margins):
        r = d.result
        for f in dataclasses.fields(r):
            v = getattr(r, f.name)
            if isinstance(v, np.ndarray):
                out[f"{r.name}/design/{f.name}"] = v
        if d.adaptive is not None:
            ad = d.adaptive
            src = ad.design if hasattr(ad, "design") else ad
            for k in dir(src):
                if k.startswith("_"):
                    continue
                try:
                    v = getattr(src, k)
                except Exception:  # noqa: BLE001 - properties that need arguments
                    continue
                if isinstance(v, np.ndarray) and v.dtype.kind in "fcib":
                    out[f"{r.name}/adaptive/{k}"] = v
        for k, v in m.arrays().items():
            out[f"{r.name}/margins/{k}"] = v
        out[f"{r.name}/margins/failures"] = np.array([(x.point, zlib.crc32(f'{x.break_point}/{x.channel}/{x.quantity}'.encode()), x.value,
                                                        x.required, x.frequency_rad_s) for x in m.failures], float).reshape(-1, 5)
    return out


def stages(cfg, env, timing: dict | None = None):
    from schedgen.analysis.margins.grid import margins_envelope
    from schedgen.design.grid import design_envelope

    t0 = time.process_time()
    designs = design_envelope(env, cfg.design)
    t1 = time.process_time()
    margins = margins_envelope(designs, cfg.margins)
    t2 = time.process_time()
    if timing is not None:
        timing["design"] = timing.get("design", 0.0) + t1 - t0
        timing["margins"] = timing.get("margins", 0.0) + t2 - t1
    return designs, margins


def run_all(data, timing=None) -> dict[str, np.ndarray]:
    out = {}
    for name, (cfg, chunk_envs) in data.items():
        parts = [arrays(*stages(cfg, env, timing if name == "f16_40" else None)) for env in chunk_envs]
        for k in parts[0]:
            if k.endswith("failures"):
                out[f"{name}/{k}"] = np.concatenate([p[k] for p in parts])
            elif parts[0][k].ndim and all(p[k].shape[0] == c.feasible.size for p, c in zip(parts, chunk_envs)):
                out[f"{name}/{k}"] = np.concatenate([p[k] for p in parts])
            else:
                out[f"{name}/{k}"] = parts[0][k]
    return out


def compare(new: dict, ref: dict, rtol: float) -> bool:
    ok = True
    worst = {}
    for k in sorted(set(ref) | set(new)):
        if k not in ref or k not in new:
            print(f"  {k}: only in {'new' if k in new else 'ref'}")
            ok = False
            continue
        a, b = np.asarray(new[k]), np.asarray(ref[k])
        if k.endswith("failures"):
            same = a.shape == b.shape and np.array_equal(a[:, :2], b[:, :2]) and np.array_equal(a[:, 3], b[:, 3])
            if not same:
                print(f"  {k}: failure list differs ({len(a)} vs {len(b)})")
                ok = False
                continue
            a, b = a[:, [2, 4]], b[:, [2, 4]]
        if a.shape != b.shape:
            print(f"  {k}: shape {a.shape} vs {b.shape}")
            ok = False
            continue
        if a.dtype.kind in "ib" or k.endswith(("stable", "meets_requirements", "designed")):
            if not np.array_equal(a, b):
                print(f"  {k}: integers differ at {np.count_nonzero(a != b)} entries")
                ok = False
            continue
        fa, fb = np.isfinite(a), np.isfinite(b)
        if not (np.array_equal(fa, fb) and np.array_equal(np.isnan(a), np.isnan(b))
                and np.array_equal(a[np.isinf(a)], b[np.isinf(b)])):
            print(f"  {k}: NaN/inf pattern differs ({np.count_nonzero(fa != fb)} entries)")
            ok = False
            continue
        if not fa.any():
            continue
        if k.split("/")[-1] == "poles" or a.dtype.kind == "c":
            err = np.abs(a[fa] - b[fa]).max() / max(np.abs(b[fa]).max(), 1e-300)
        else:
            # relative per point in norm (gains), elementwise for scalars
            x, y = np.where(fa, a, 0.0), np.where(fb, b, 0.0)
            if x.ndim >= 2:
                num = np.linalg.norm((x - y).reshape(len(x), -1), axis=1)
                den = np.linalg.norm(y.reshape(len(y), -1), axis=1)
            else:
                num, den = np.abs(x - y), np.abs(y)
            with np.errstate(invalid="ignore", divide="ignore"):
                rel = np.where(num == 0, 0.0, num / np.where(den == 0, 1.0, den))
            err = float(rel.max())
        worst[k] = err
        if err > rtol:
            print(f"  {k}: relative difference {err:.3g} > {rtol:g}")
            ok = False
    top = sorted(worst.items(), key=lambda kv: -kv[1])[:8]
    print("  largest relative differences: " + ", ".join(f"{k} {v:.2g}" for k, v in top))
    return ok


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--save", type=Path)
    p.add_argument("--compare", type=Path)
    p.add_argument("--rtol", type=float, default=1e-10)
    p.add_argument("--time", type=int, default=0, help="repeat the F-16 stages R times; min CPU seconds")
    p.add_argument("--split", action="store_true", help="also run every chunk in two halves: bit-identical?")
    p.add_argument("--cache", type=Path, default=Path("/tmp"))
    args = p.parse_args()
    from threadpoolctl import threadpool_limits

    threadpool_limits(limits=1, user_api="blas")  # as the pipeline's chunks run (schedgen.run.parallel)
    data = envs(args.cache)
    ok = True
    if args.save or args.compare:
        new = run_all(data)
        if args.save:
            np.savez_compressed(args.save, **new)
            print(f"saved {len(new)} arrays to {args.save}")
        if args.compare:
            ref = dict(np.load(args.compare, allow_pickle=False))
            print(f"compare with {args.compare} (rtol {args.rtol:g}):")
            ok = compare(new, ref, args.rtol) and ok
            print("  same within tolerance" if ok else "  DIFFERENT")
    if args.split:
        for name, (cfg, chunk_envs) in data.items():
            for env in chunk_envs:
                n = env.feasible.shape[0]
                if n < 2:
                    continue
                whole = arrays(*stages(cfg, env))
                a = arrays(*stages(cfg, half(env, slice(0, n // 2))))
                b = arrays(*stages(cfg, half(env, slice(n // 2, n))))
                for k, v in whole.items():
                    if k.endswith("failures") or v.ndim == 0 or v.shape[0] != env.feasible.size:
                        continue
                    if not np.array_equal(np.concatenate([a[k], b[k]]), v, equal_nan=True):
                        print(f"  split {name}: {k} not bit-identical")
                        ok = False
        print("split: bit-identical" if ok else "split: DIFFERENT")
    if args.time:
        runs = []
        for _ in range(args.time):
            t: dict = {}
            for env in data["f16_40"][1]:
                stages(data["f16_40"][0], env, t)
            runs.append(t)
        print("F-16 40x40 CPU s (min of %d): design %.3f, margins %.3f" % (
            args.time, min(r["design"] for r in runs), min(r["margins"] for r in runs)))
    sys.exit(0 if ok else 1)


if __name__ == "__main__":
    main()
