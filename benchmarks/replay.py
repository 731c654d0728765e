"""End-to-end replay benchmark (issue 7): throughput as a multiple of real time for a simulated
D435 bag (640x480 point clouds, 15 Hz; zstd chunks as simulated, and the same messages
uncompressed) and VLP-16 bag (10 Hz), where the time goes per frame,
and peak RSS of replaying a 1-minute and a 10-minute bag (memory must not grow with the bag's
length). Each replay runs in its own process; prints one JSON document on stdout.

    /work/venv/bin/python benchmarks/replay.py [--seconds 20] [--memory-seconds 60]
        [--long-seconds 600] [--repeat 3] [--no-memory] [--uncompressed] [--keep DIR]
        [--compare SRC]

Read limit (issue 19), measured in the same run: per bag, what reading it costs and nothing
else: every chunk the replay reads is read, CRC-checked and decompressed, and every cloud
message deserialised (CDR) and viewed as x, y, z (``read_limit``). On one core (one process over
all chunks) and on two (two processes over alternate chunks, started together after their
imports); ``limit_realtime_factor`` is bag seconds per wall second. Every replay's throughput is
also given as a fraction of it: ``serial_fraction_of_1core_limit``,
``pipelined_fraction_of_2core_limit``. Start-up (``startup``): wall time of
``python -m rowbag replay`` on a 0.3 s VLP-16 bag (3 frames: the rest is imports and building
the NMPC), of ``python -c "import rowbag.cli"`` and of an empty interpreter, medians over
``--repeat``. Before the replays the default configuration's compiled NMPC NLPs are put into
the cache (``nmpc_compiled``: compiled now or found there), so the replays
(``replay.nmpc_compile: auto``) use them. ``--compare SRC``: every replay and the start-up are also run with the rowbag
package found in SRC (e.g. ``git archive`` of an older commit), interleaved with the current
one, and reported under ``compare`` with the ratios current / SRC.

Every bag is replayed with the default configuration (``replay.pipeline: auto``: pipelined, with
prefetch worker processes, for bags of >= 150 MB of chunk data while >= 1.5 CPUs are idle;
``auto_chose_pipeline``), pipelined (``<name>_pipelined``) and serially (``<name>_serial``),
alternately, so that all see the same machine load; ``pipelined_over_serial`` compares the last
two. Note: with the kernel's autogroup scheduling, a replay gets at most its session's share of
the CPUs, so the pipeline gains only while other sessions leave a CPU idle.
Per bag, every figure is the median over ``--repeat`` replays measured in the same run. The
per-frame breakdown (``per_frame_ms``, means) comes from the replay itself (navigator time per
frame, frames.csv; stage medians in ``stage_median_ms``) plus one extra pass over the same bag that only reads (MCAP chunks, zstd, CDR)
and decodes the clouds; ``outputs_and_loop`` is what remains (frames.csv, events.jsonl,
replay.mcap, TF lookups, Python overhead; in a pipelined replay the reading and the row
reduction run in the workers, so there the breakdown describes the serial work, not the wall
time). ``cpu_realtime_factor_incl_setup`` divides by the process CPU time of the whole
``replay_bag`` call (NMPC build and imports included), which a loaded machine (see
``load_average``) inflates less than wall time; ``worker_cpu_s`` is the prefetch workers' CPU
time after their fork from the forkserver (its one-time imports, ~0.7 s, are not counted).
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def simulate_bag(path: Path, sensor: str, seconds: float, rate: float | None, full_res: bool = False) -> Path:
    """A straight-row bag; ``full_res``: undecimated 640x480 camera clouds (~250k points)."""
    from rowbag.config import Config
    from rowbag.sim.simulate import SimOptions, simulate

    if not path.exists():
        cfg = Config()
        if full_res:
            cfg.sim.camera_width, cfg.sim.camera_height = 640, 480
        simulate(SimOptions(world="straight", sensor=sensor, duration=seconds, image_mode="cloud", targets=0,
                            sensor_rate=rate, decimation=1 if full_res else 4), cfg, path)
    return path


def uncompressed_copy(src: Path, dst: Path) -> Path:
    """The same messages in an MCAP without chunk compression (what ``ros2 bag record`` writes
    by default): separates zstd decompression from rowbag's own per-frame time."""
    from mcap.reader import make_reader
    from mcap.writer import CompressionType, Writer

    if dst.exists():
        return dst
    with open(src, "rb") as fi, open(dst, "wb") as fo:
        reader = make_reader(fi)
        w = Writer(fo, compression=CompressionType.NONE)
        w.start(profile=reader.get_header().profile, library="rowbag benchmarks/replay.py")
        schemas: dict[int, int] = {}
        channels: dict[int, int] = {}
        for schema, channel, msg in reader.iter_messages(log_time_order=True):
            if schema is not None and schema.id not in schemas:
                schemas[schema.id] = w.register_schema(schema.name, schema.encoding, schema.data)
            if channel.id not in channels:
                channels[channel.id] = w.register_channel(channel.topic, channel.message_encoding,
                                                          schemas.get(channel.schema_id, 0), channel.metadata)
            w.add_message(channels[channel.id], msg.log_time, msg.data, msg.publish_time, msg.sequence)
        w.finish()
    return dst


def read_pass(bag_path: Path, topics: list[str], cloud_topic: str | None) -> dict:
    """Median ms per cloud frame to read + deserialise every replayed message, and to decode the
    cloud as the replay does (zero-copy x, y, z view) and as the full decoder does."""
    from rowbag.io import decode
    from rowbag.io.reader import open_bag

    read_s, xyz_ms, full_ms, frames = 0.0, [], [], 0
    with open_bag(bag_path) as bag:
        t = time.perf_counter()
        for bm in bag.messages(topics=topics):
            if bm.topic == cloud_topic:
                read_s += time.perf_counter() - t
                frames += 1
                t0 = time.perf_counter()
                decode.pointcloud2_to_xyz_cloud(bm.msg)
                t1 = time.perf_counter()
                decode.pointcloud2_to_cloud(bm.msg)
                t2 = time.perf_counter()
                xyz_ms.append((t1 - t0) * 1e3)
                full_ms.append((t2 - t1) * 1e3)
                t = time.perf_counter()
        read_s += time.perf_counter() - t
    med = lambda v: round(float(np.median(v)), 3) if v else None  # noqa: E731
    return {"read_ms": round(read_s * 1e3 / max(frames, 1), 3), "decode_xyz_view_ms": med(xyz_ms),
            "decode_full_ms": med(full_ms)}


def read_limit_child(bag: str, part: int, parts: int) -> None:
    """Read chunks ``part, part + parts, ...`` of the replay's plan: CRC, decompression, and CDR
    deserialisation + x, y, z view of every cloud; wait for a line on stdin before starting
    (so that several processes start together after their imports); print times and counts."""
    from rowbag.io import decode
    from rowbag.io.reader import open_bag
    from rowbag.io.roles import detect_roles

    with open_bag(bag) as b:
        roles = detect_roles(b.topics)
        topics = sorted({v for k, v in roles.as_dict().items() if v and k in ("cloud", "odom", "cmd_vel", "tf", "start", "cancel")})
        plan = b.chunk_plan(topics)
        mine = plan.chunks[part::parts]
        cloud, msgtype = roles.cloud, b.topics[roles.cloud].msgtype
        print("ready", flush=True)
        sys.stdin.readline()
        t0, c0 = time.perf_counter(), time.process_time()
        clouds = nbytes = 0
        for ci in mine:
            for _t, (topic, _lt, data) in b.chunk_messages(ci, plan, lambda k, m: None):
                if topic == cloud:
                    msg = b.decode(topic, msgtype, data)
                    decode.pointcloud2_to_xyz_cloud(msg)
                    clouds += 1
                    nbytes += len(data)
        t1, c1 = time.perf_counter(), time.process_time()
    print(json.dumps({"t0": t0, "t1": t1, "cpu_s": c1 - c0, "clouds": clouds, "chunks": len(mine), "cloud_mb": nbytes / 1e6}))


def read_limit(bag: Path, parts: int, repeat: int) -> dict:
    """The read limit with ``parts`` processes (medians over ``repeat``): wall from the first
    start to the last end, bag seconds per wall second."""
    from rowbag.io.reader import open_bag

    with open_bag(bag) as b:
        duration = b.duration
    walls, cpus = [], []
    for _ in range(repeat):
        procs = [subprocess.Popen([sys.executable, __file__, "--read-limit", str(bag), str(k), str(parts)],
                                  stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True) for k in range(parts)]
        for p in procs:
            assert p.stdout.readline().strip() == "ready"
        for p in procs:
            p.stdin.write("go\n")
            p.stdin.flush()
        outs = [json.loads(p.communicate()[0].strip().splitlines()[-1]) for p in procs]
        walls.append(max(o["t1"] for o in outs) - min(o["t0"] for o in outs))
        cpus.append(sum(o["cpu_s"] for o in outs))
    wall = float(np.median(walls))
    return {"processes": parts, "wall_s": round(wall, 3), "cpu_s": round(float(np.median(cpus)), 3),
            "clouds": sum(o["clouds"] for o in outs), "chunks": sum(o["chunks"] for o in outs),
            "cloud_mb": round(sum(o["cloud_mb"] for o in outs), 1),
            "limit_realtime_factor": round(duration / wall, 3), "repeats": repeat}


def startup(tiny: Path, out: Path, env: dict, repeat: int) -> dict:
    """Medians over ``repeat`` of: ``python -m rowbag replay TINY`` (start-up + 3 frames),
    ``python -c "import rowbag.cli"``, an empty interpreter."""
    def wall(cmd: list[str]) -> float:
        t = time.perf_counter()
        subprocess.run(cmd, env=env, check=True, capture_output=True, cwd=out.parent)  # not the checkout: -m finds PYTHONPATH's rowbag
        return time.perf_counter() - t

    cli, imp, bare = [], [], []
    for _ in range(repeat):
        cli.append(wall([sys.executable, "-m", "rowbag", "replay", str(tiny), "-o", str(out), "--force", "-q"]))
        imp.append(wall([sys.executable, "-c", "import rowbag.cli"]))
        bare.append(wall([sys.executable, "-c", "pass"]))
    med = lambda v: round(float(np.median(v)), 3)  # noqa: E731
    return {"replay_tiny_bag_s": med(cli), "import_cli_s": med(imp), "python_s": med(bare), "repeats": repeat}


def compile_nmpc() -> dict:
    """Make sure the default configuration's compiled NLPs (those of a first start) are in the
    cache (rowbag.control.compiled), as a replay with ``replay.nmpc_compile: auto`` then uses
    them; the wall time of compiling them if they were not."""
    from rowbag.config import Config
    from rowbag.control import compiled
    from rowbag.control.nmpc import NmpcController

    t = time.perf_counter()
    c = NmpcController(Config().nmpc, compiled="on")
    c.warm_up(full=False)
    cached = not c._compiled._queued and not c._compiled._pending
    ok = c.wait_compiled(900.0)
    return {"cache_dir": str(compiled.cache_dir()), "were_cached": cached, "ready": ok,
            "compile_wall_s": 0.0 if cached else round(time.perf_counter() - t, 1)}


def child(bag: str, out: str, breakdown: bool, pipeline: str) -> None:
    """Replay one bag; print wall / CPU time, frames, real-time factor, stage medians, peak RSS."""
    from rowbag.config import Config
    from rowbag.replay import replay_bag

    t, c = time.perf_counter(), time.process_time()
    s = replay_bag(Path(bag), Path(out), Config(), progress=False, timings=True, pipeline=pipeline)
    total, cpu = time.perf_counter() - t, time.process_time() - c
    frames, replayed = s["frames"], s["bag"]["replayed_s"]
    res = {
        "frames": frames, "bag_s": s["bag"]["duration_s"],
        "realtime_factor": s["timing"]["realtime_factor"], "loop_wall_s": s["timing"]["wall_s"],
        "total_wall_s": round(total, 3), "cpu_s": round(cpu, 3),
        "worker_cpu_s": s["timing"]["pipeline"]["worker_cpu_s"],
        "cpu_realtime_factor_incl_setup": round(replayed / cpu, 3) if cpu > 0 else None,
        "pipeline_workers": s["timing"]["pipeline"]["workers"],
        "clouds_redone_in_main": s["timing"]["pipeline"]["clouds_redone_in_main"],
        "stage_median_ms": s["timing"]["stage_median_ms"],
        "peak_rss_mb": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0, 1),
        "worker_peak_rss_mb": s["timing"]["pipeline"]["worker_peak_rss_mb"],
    }
    if breakdown:
        roles = s["roles"]
        topics = sorted({v for k, v in roles.items() if v and k in ("cloud", "odom", "cmd_vel", "tf", "start", "cancel")})
        rp = read_pass(Path(bag), topics, roles.get("cloud"))
        wall_ms = s["timing"]["wall_s"] * 1e3 / max(frames, 1)
        with open(Path(out) / "frames.csv", newline="") as f:
            nav_ms = float(np.mean([float(r["frame_ms"]) for r in csv.DictReader(f)]))  # navigator, mean
        res["per_frame_ms"] = {  # means, so that the parts add up to the wall time per frame
            "wall_per_frame": round(wall_ms, 3), "budget_for_5x": round(1e3 / (5 * frames / replayed), 3),
            "read_deserialise": rp["read_ms"], "decode_cloud": rp["decode_xyz_view_ms"],
            "navigator": round(nav_ms, 3),
            "outputs_and_loop": round(wall_ms - rp["read_ms"] - rp["decode_xyz_view_ms"] - nav_ms, 3),
        }
        res["decode_full_ms"] = rp["decode_full_ms"]  # pointcloud2_to_cloud (finite gather + rgb), median
    print(json.dumps(res))


def run_child(bag: Path, out: Path, breakdown: bool = True, pipeline: str = "auto", env: dict | None = None) -> dict:
    cmd = [sys.executable, __file__, "--child", str(bag), str(out), "--pipeline", pipeline] + ([] if breakdown else ["--no-breakdown"])
    r = subprocess.run(cmd, capture_output=True, text=True, check=True, env=env)
    return json.loads(r.stdout.strip().splitlines()[-1])


def median_of(runs: list[dict]) -> dict:
    """Element-wise median of the numeric leaves of several child results (same keys)."""
    out: dict = {}
    for k, v in runs[0].items():
        if isinstance(v, dict):
            out[k] = median_of([r[k] for r in runs])
        elif isinstance(v, (int, float)) and not isinstance(v, bool):
            out[k] = round(float(np.median([r[k] for r in runs])), 3)
        else:
            out[k] = v
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=20.0, help="length of the throughput bags")
    ap.add_argument("--memory-seconds", type=float, default=60.0)
    ap.add_argument("--long-seconds", type=float, default=600.0)
    ap.add_argument("--memory-rate", type=float, default=5.0, help="camera Hz of the memory bags")
    ap.add_argument("--repeat", type=int, default=3, help="replays per throughput bag (medians reported)")
    ap.add_argument("--no-memory", action="store_true", help="skip the 1-minute / 10-minute RSS bags")
    ap.add_argument("--keep", type=Path, default=None, help="keep / reuse the simulated bags here")
    ap.add_argument("--uncompressed", action="store_true", help="also the D435 bag without chunk compression")
    ap.add_argument("--compare", type=Path, default=None, help="also run every replay with the rowbag package in this directory")
    ap.add_argument("--modes", default="auto,on,off", help="replay.pipeline modes to run (comma-separated)")
    ap.add_argument("--child", nargs=2, metavar=("BAG", "OUT"))
    ap.add_argument("--read-limit", nargs=3, metavar=("BAG", "PART", "PARTS"))
    ap.add_argument("--no-breakdown", action="store_true")
    ap.add_argument("--pipeline", default="auto", choices=("auto", "on", "off"), help="(child) replay.pipeline")
    a = ap.parse_args()
    if a.child:
        child(*a.child, breakdown=not a.no_breakdown, pipeline=a.pipeline)
        return
    if a.read_limit:
        read_limit_child(a.read_limit[0], int(a.read_limit[1]), int(a.read_limit[2]))
        return
    from rowbag.replay import idle_cpus

    load_before, idle_before = os.getloadavg(), idle_cpus(1.0)
    with tempfile.TemporaryDirectory() as tmp:
        d = a.keep or Path(tmp)
        d.mkdir(parents=True, exist_ok=True)
        d435 = simulate_bag(d / f"d435_640x480_{a.seconds:g}s.mcap", "d435", a.seconds, 15.0, full_res=True)
        bags = {"d435_640x480_15hz": d435}
        if a.uncompressed:
            bags["d435_640x480_15hz_uncompressed"] = uncompressed_copy(d435, d / f"d435_640x480_{a.seconds:g}s_raw.mcap")
        bags["vlp16_10hz"] = simulate_bag(d / f"vlp16_{a.seconds:g}s.mcap", "vlp16", a.seconds, 10.0)
        tiny = simulate_bag(d / "vlp16_0.3s.mcap", "vlp16", 0.3, 10.0)
        modes = [m for m in a.modes.split(",") if m]
        here = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1]))
        codes = {"current": here} | ({"compare": dict(os.environ, PYTHONPATH=str(a.compare.resolve()))} if a.compare else {})
        nmpc_compiled = compile_nmpc()
        limits = {name: {"1core": read_limit(bag, 1, a.repeat), "2core": read_limit(bag, 2, a.repeat)} for name, bag in bags.items()}
        results, compare = {}, {}
        for name, bag in bags.items():
            runs = {(code, mode): [] for code in codes for mode in modes}
            for _ in range(a.repeat):  # alternate, so that every mode and code sees the same load
                for code, mode in runs:
                    runs[(code, mode)].append(run_child(bag, d / f"out_{name}_{code}_{mode}", pipeline=mode, env=codes[code]))
            suffix = {"auto": "", "on": "_pipelined", "off": "_serial"}
            for (code, mode), rs in runs.items():
                (results if code == "current" else compare)[f"{name}{suffix[mode]}"] = median_of(rs) | {"repeats": a.repeat}
        starts = {code: startup(tiny, d / f"out_tiny_{code}", env, a.repeat) for code, env in codes.items()}
        if not a.no_memory:  # both paths: the pipelined one adds worker processes (their peak RSS too)
            for name, secs in (("memory_short", a.memory_seconds), ("memory_long", a.long_seconds)):
                bag = simulate_bag(d / f"mem_{secs:g}s.mcap", "d435", secs, a.memory_rate)
                results[name] = run_child(bag, d / f"out_{name}", breakdown=False, pipeline="on")
                results[f"{name}_serial"] = run_child(bag, d / f"out_{name}_serial", breakdown=False, pipeline="off")
    def rtf(res: dict, key: str) -> float | None:
        return res[key]["realtime_factor"] if key in res else None

    def fractions(res: dict) -> dict:
        out = {}
        for name in bags:
            lim1, lim2 = limits[name]["1core"]["limit_realtime_factor"], limits[name]["2core"]["limit_realtime_factor"]
            ser, pip = rtf(res, f"{name}_serial"), rtf(res, f"{name}_pipelined")
            out[name] = {"serial_fraction_of_1core_limit": None if ser is None else round(ser / lim1, 3),
                         "pipelined_fraction_of_2core_limit": None if pip is None else round(pip / lim2, 3),
                         "pipelined_fraction_of_1core_limit": None if pip is None else round(pip / lim1, 3)}
        return out

    report = {
        "results": results,
        "read_limit": limits,
        "startup": starts["current"],
        "nmpc_compiled": nmpc_compiled,
        "fraction_of_read_limit": fractions(results),
        "realtime_factor": {name: {m: rtf(results, name + sfx) for m, sfx in (("auto", ""), ("pipelined", "_pipelined"), ("serial", "_serial"))}
                            for name in bags},
        "stage_median_ms": {name + sfx: results[name + sfx]["stage_median_ms"] for name in bags
                            for sfx in ("", "_pipelined", "_serial") if name + sfx in results},
        "auto_chose_pipeline": {name: results[name]["pipeline_workers"] > 0 for name in bags if name in results},
        "load_average": {"before": [round(x, 2) for x in load_before], "after": [round(x, 2) for x in os.getloadavg()]},
        "idle_cpus_before": None if idle_before is None else round(idle_before, 2),  # over 1 s, before the first replay
        "cpu_count": os.cpu_count(),
    }
    if compare:
        report["compare"] = {
            "src": str(a.compare), "results": compare, "startup": starts["compare"],
            "fraction_of_read_limit": fractions(compare),
            "current_over_compare_realtime_factor": {k: round(results[k]["realtime_factor"] / compare[k]["realtime_factor"], 3)
                                                      for k in compare},
        }
    if not a.no_memory:
        for suffix in ("", "_serial"):
            short, long_ = results[f"memory_short{suffix}"]["peak_rss_mb"], results[f"memory_long{suffix}"]["peak_rss_mb"]
            report.update({f"peak_rss_mb_short{suffix}": short, f"peak_rss_mb_long{suffix}": long_,
                           f"rss_ratio_long_over_short{suffix}": round(long_ / short, 3)})
        workers = [results[f"memory_{n}"]["worker_peak_rss_mb"] for n in ("short", "long")]
        report.update(worker_peak_rss_mb_short=workers[0], worker_peak_rss_mb_long=workers[1])
    print(json.dumps(report, indent=2))


if __name__ == "__main__":
    main()
