"""Regenerate the sample corpus with ``rowbag simulate`` (byte-identical to the committed files).

    python sample_data/regenerate.py            # rewrite the files in sample_data/
    python sample_data/regenerate.py --check    # regenerate into a temporary folder and compare bytes

Every run is a pure function of its command line and ``sample_data/sim.yaml``.
"""

from __future__ import annotations

import argparse
import filecmp
import subprocess
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
CONFIG = HERE / "sim.yaml"
BUDGET_BYTES = 40 * 1000 * 1000

COMMON = ["--duration", "38", "--rate", "5", "-q"]
RUNS: dict[str, list[str]] = {
    # Jackal + D435 in a straight row, two orange fruit boxes and a blue decoy; images (jpeg colour,
    # 16UC1 depth) at 160x90 and a 80x45 point cloud
    "straight_d435_fruitbox": ["--world", "straight", "--sensor", "d435", "--seed", "1", "--targets", "2", "--decoys", "1",
                               "--image-mode", "both", "--decimation", "4", "--cloud-stride", "2", "--compressed"],
    # Jackal + D435 in a curved row (radius 30 m), point cloud only at 80x45
    "curved_d435": ["--world", "curved", "--sensor", "d435", "--seed", "2", "--targets", "0",
                    "--image-mode", "cloud", "--decimation", "8"],
    # Husky + D455 under a pergola (4 m rows, canopy closed overhead) on the right lane: degraded GPS
    "pergola_d455_gps": ["--world", "pergola", "--sensor", "d455", "--rover", "husky", "--seed", "3", "--targets", "0",
                         "--offset", "-1.0", "--image-mode", "cloud", "--decimation", "8"],
    # Husky + VLP-16 in a straight row with one fruit box
    "straight_vlp16": ["--world", "straight", "--sensor", "vlp16", "--rover", "husky", "--seed", "4", "--targets", "1"],
}


def generate(out_dir: Path, names: list[str]) -> list[Path]:
    written = []
    for name in names:
        out = out_dir / f"{name}.mcap"
        cmd = [sys.executable, "-m", "rowbag", "simulate", "-c", str(CONFIG), *RUNS[name], *COMMON, "-o", str(out)]
        if subprocess.run(cmd).returncode != 0:
            raise SystemExit(f"regenerate: rowbag simulate failed for {name}")
        written += [out, out.with_suffix(".truth.json")]
    return written


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="compare a fresh regeneration with the committed files")
    parser.add_argument("names", nargs="*", choices=[[], *RUNS], help="runs to regenerate (default: all)")
    args = parser.parse_args()
    names = args.names or list(RUNS)
    if not args.check:
        files = generate(HERE, names)
        total = sum(f.stat().st_size for f in HERE.glob("*") if f.is_file())
        print(f"wrote {len(files)} files; sample_data/ holds {total / 1e6:.1f} MB (budget {BUDGET_BYTES / 1e6:.0f} MB)")
        return 0 if total <= BUDGET_BYTES else 1
    with tempfile.TemporaryDirectory() as tmp:
        different = [f.name for f in generate(Path(tmp), names) if not filecmp.cmp(f, HERE / f.name, shallow=False)]
    print("identical" if not different else f"differ: {', '.join(different)}")
    return 0 if not different else 1


if __name__ == "__main__":
    sys.exit(main())
