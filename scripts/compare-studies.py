#!/usr/bin/env python3
"""Compare two finished runs of the same study (e.g. before and after a refactor).

usage: compare-studies.py MIDSOLE_BIN STORE_A STORE_B [--rel 1e-12]

For each of the stages solve, metabolics and statistics, takes the newest
artifact of each store and compares
  * every Parquet table both have, value by value (numbers to a relative
    tolerance, everything else exactly), through `midsole show` (which prints
    f64 in shortest round-trip form, so nothing is lost), and
  * for solve, every item's output files by SHA-256 (from the item manifests),
    matched by item id.
Prints one line per table and exits 1 if anything differs.
"""

import argparse
import csv
import io
import json
import math
import pathlib
import subprocess
import sys

STAGES = ["solve", "metabolics", "statistics"]
# Measured seconds differ from run to run by design.
SKIP_TABLES = {"timings"}


def newest(store: pathlib.Path, stage: str) -> pathlib.Path:
    dirs = [d for d in (store / stage).iterdir() if d.is_dir() and not d.name.startswith(".") and d.name != "items"]
    if not dirs:
        sys.exit(f"{store}: no {stage} artifact")
    return max(dirs, key=lambda d: (d / "manifest.json").stat().st_mtime)


def table(bin_: str, path: pathlib.Path):
    out = subprocess.run([bin_, "show", str(path)], check=True, capture_output=True, text=True).stdout
    lines = [l for l in out.splitlines() if not l.startswith("#")]
    rows = list(csv.reader(io.StringIO("\n".join(lines))))
    return rows[0], rows[1:]


def same(a: str, b: str, rel: float) -> bool:
    if a == b:
        return True
    try:
        x, y = float(a), float(b)
    except ValueError:
        return False
    if math.isnan(x) and math.isnan(y):
        return True
    return abs(x - y) <= rel * max(abs(x), abs(y))


def compare_tables(bin_, a: pathlib.Path, b: pathlib.Path, rel: float) -> bool:
    ok = True
    for pa in sorted(a.glob("*.parquet")):
        if pa.stem in SKIP_TABLES:
            continue
        pb = b / pa.name
        if not pb.exists():
            print(f"  {pa.name}: missing in B")
            ok = False
            continue
        (ha, ra), (hb, rb) = table(bin_, pa), table(bin_, pb)
        if ha != hb or len(ra) != len(rb):
            print(f"  {pa.name}: columns or row count differ ({len(ra)} vs {len(rb)} rows)")
            ok = False
            continue
        # Item keys may legitimately differ when a stage version changed; compare the rest.
        cols = [i for i, h in enumerate(ha) if h not in ("item_key",)]
        bad = [(r, ha[c], x[c], y[c]) for r, (x, y) in enumerate(zip(ra, rb)) for c in cols if not same(x[c], y[c], rel)]
        worst = 0.0
        for x, y in zip(ra, rb):
            for c in cols:
                try:
                    u, v = float(x[c]), float(y[c])
                    if u != v and not (math.isnan(u) and math.isnan(v)):
                        worst = max(worst, abs(u - v) / max(abs(u), abs(v)))
                except ValueError:
                    pass
        status = "equal" if not bad else f"{len(bad)} values differ, e.g. row {bad[0][0]} {bad[0][1]}: {bad[0][2]} vs {bad[0][3]}"
        print(f"  {pa.name}: {len(ra)} rows, {status} (max relative difference {worst:.3g})")
        ok = ok and not bad
    return ok


def item_hashes(store: pathlib.Path, solve_dir: pathlib.Path):
    items = json.loads((solve_dir / "manifest.json").read_text())["items"]
    out = {}
    for item_id, key in items.items():
        m = json.loads((store / "solve" / "items" / key / "manifest.json").read_text())
        out[item_id] = {o["file"]: o["sha256"] for o in m["outputs"]}
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("bin")
    ap.add_argument("store_a", type=pathlib.Path)
    ap.add_argument("store_b", type=pathlib.Path)
    ap.add_argument("--rel", type=float, default=1e-12)
    a = ap.parse_args()
    ok = True
    for stage in STAGES:
        da, db = newest(a.store_a, stage), newest(a.store_b, stage)
        print(f"{stage}: {da.name[:12]} vs {db.name[:12]}")
        ok &= compare_tables(a.bin, da, db, a.rel)
        if stage == "solve":
            ha, hb = item_hashes(a.store_a, da), item_hashes(a.store_b, db)
            files = {}
            for item_id in sorted(set(ha) | set(hb)):
                for f in sorted(set(ha.get(item_id, {})) | set(hb.get(item_id, {}))):
                    s = files.setdefault(f, [0, 0])
                    s[0] += 1
                    if ha.get(item_id, {}).get(f) == hb.get(item_id, {}).get(f):
                        s[1] += 1
            for f, (n, eq) in sorted(files.items()):
                print(f"  items/{f}: {eq} of {n} byte-identical")
                ok &= f == "record.json" or eq == n
    print("SAME" if ok else "DIFFERENT")
    sys.exit(0 if ok else 1)


if __name__ == "__main__":
    main()
