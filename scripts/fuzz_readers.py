"""Fuzz every reader pacp has with a bigger batch than the tests, and print its figures (issue #43).

    .venv/bin/python scripts/fuzz_readers.py --cases 300 --cli 10

For each reader of ``tests/hostile_inputs.py`` (``.pacp`` of versions 3 and 2, update files, scenario and
training-config YAML, λ tables, the export folder's MANIFEST.json, entropy_model.npz, context tables and .pacp
files as the standalone decoder reads them): ``--cases`` damaged files read in this process and ``--cli`` more through the command line in fresh
processes (hypothesis draws them, afresh each run unless ``--seed``), and the crafted files of the issue (the
billion laughs, a 50 MB YAML file, an LZMA bomb). Prints, per reader: cases run, refused cleanly, accepted,
the worst time of a case, the growth of this process's peak memory over the batch (after the valid file was
read once, so that imports are not counted), and the fresh processes' worst time and peak memory, beside the
peak of a fresh process reading the valid file (what starting the command costs). A case that ends in a
traceback, a hang or a message of more than one line stops the run with that case's error: that is a bug.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / "tests"))

from hypothesis import HealthCheck, given, seed, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from hostile_inputs import READERS, judge, judge_cli, peak_rss_mb  # noqa: E402


def batch(reader, count: int, check, folder: Path, fixed_seed: int | None) -> list:
    outcomes = []

    @settings(max_examples=count, deadline=None, database=None,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large, HealthCheck.filter_too_much])
    @given(data=st.data())
    def case(data):
        outcomes.append(check(reader, reader.case(data.draw), folder))

    (seed(fixed_seed)(case) if fixed_seed is not None else case)()
    return outcomes


def crafted_cases(folder: Path) -> list[tuple]:
    """The issue's crafted files: (case, seconds to refuse in this process, growth of the peak memory, seconds
    and peak memory through the command in a fresh process, the message)."""
    import lzma
    import struct
    import zlib

    from pacp_codec.update import MAGIC
    from pacp_optimizer.scenario import load_scenario
    from pacp_training.config import load_config
    from test_yaml_input import billion_laughs

    from hostile_inputs import Reader, scenario_reader, update_reader

    cases = []
    for kind, read, command in (
            ("scenario", load_scenario, scenario_reader(folder).cli),
            ("config", load_config, lambda p, out: ["pacp", "train", "--config", str(p), "--print-config"])):
        for name, text in (("billion laughs", billion_laughs(9)), ("50 MB", "a: '" + "x" * (50 << 20) + "'\n"),
                           ("!!python/object", "a: !!python/object:os.system {}\n")):
            cases.append((f"{kind}: {name}", Reader(kind, ".yaml", b"", read, command), text.encode()))
    update = update_reader(folder)
    compressor = lzma.LZMACompressor(format=lzma.FORMAT_RAW, filters=[{"id": lzma.FILTER_LZMA2, "preset": 0}])
    stream = compressor.compress(b'{"format":"pacp-update"}\n')
    stream += b"".join(compressor.compress(bytes(1 << 20)) for _ in range(256)) + compressor.flush()
    body = MAGIC + update.seed[8:24] + struct.pack(">I", 1000) + stream
    cases.append((f"update: LZMA bomb of {len(body) // 1000} kB (256 MB)", update, body + struct.pack(">I", zlib.crc32(body))))
    rows = []
    for name, reader, data in cases:
        before = peak_rss_mb()
        inproc = judge(reader, data, folder)
        grown = peak_rss_mb() - before
        cli = judge_cli(reader, data, folder)
        assert inproc.refused and cli.refused, name
        rows.append((name, inproc.seconds, grown, cli.seconds, cli.max_rss_mb, inproc.message[-90:]))
    return rows


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--cases", type=int, default=300, help="damaged files read in this process, per reader")
    p.add_argument("--cli", type=int, default=10, help="damaged files through the command line, per reader")
    p.add_argument("--seed", type=int, help="hypothesis seed (default: drawn afresh)")
    p.add_argument("--readers", default=",".join(READERS), help=f"comma-separated, of {', '.join(READERS)}")
    args = p.parse_args(argv)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for name in args.readers.split(","):
            folder = tmp / name
            folder.mkdir()
            built = READERS[name](folder)
            for reader in built if isinstance(built, list) else [built]:
                judge(reader, reader.seed, folder)  # the valid file once: imports and first-use caches not counted
                before = peak_rss_mb()
                t0 = time.perf_counter()
                inproc = batch(reader, args.cases, judge, folder, args.seed)
                grown = peak_rss_mb() - before
                cli = batch(reader, args.cli, judge_cli, folder, args.seed) if args.cli else []
                valid_mb = judge_cli(reader, reader.seed, folder).max_rss_mb if args.cli else 0.0
                rows.append((reader.name, len(inproc), sum(o.refused for o in inproc), sum(not o.refused for o in inproc),
                             max(o.seconds for o in inproc), grown, len(cli), sum(o.refused for o in cli),
                             max((o.seconds for o in cli), default=0.0), max((o.max_rss_mb for o in cli), default=0.0),
                             valid_mb, time.perf_counter() - t0))
                print(f"{reader.name}: done in {rows[-1][-1]:.0f} s: {rows[-1][:-1]}", file=sys.stderr, flush=True)
        crafted = crafted_cases(tmp)
    print(f"{'reader':22} {'cases':>6} {'refused':>8} {'accepted':>9} {'worst s':>8} {'peak +MB':>9} | "
          f"{'cli':>4} {'refused':>8} {'worst s':>8} {'peak MB':>8} {'valid MB':>9}")
    for r in rows:
        print(f"{r[0]:22} {r[1]:6d} {r[2]:8d} {r[3]:9d} {r[4]:8.3f} {r[5]:9.1f} | {r[6]:4d} {r[7]:8d} {r[8]:8.2f} "
              f"{r[9]:8.0f} {r[10]:9.0f}")
    print("\ncrafted files of issue #43: refused in this process (s, growth of the peak MB), and through the command in "
          "a fresh process (s, including Python's and pacp's start; peak MB):")
    for name, seconds, grown, cli_s, cli_mb, message in crafted:
        print(f"  {name:36} {seconds:7.4f} s {grown:6.1f} MB | {cli_s:6.2f} s {cli_mb:6.0f} MB  {message}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
