"""The closed-loop matrix of ``rowbag bench``: worlds × sensors × lanes × seeds × controllers,
plus the target-approach rows."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any, Iterable

WORLDS = ("straight", "curved", "pergola", "riseholme")  # the thesis' kinds of row (and the reduced matrix)
# worlds that look like real scans: a bare-tree orchard, and the straight vineyard with the
# simulator's knobs set towards real canopy (rowbag.sim.world.REAL_LIKE)
REAL_LIKE_WORLDS = ("orchard", "real_like")
ALL_WORLDS = WORLDS + REAL_LIKE_WORLDS
STARTS = ("centred", "off_centre")
OFF_CENTRE = (0.4, 15.0)  # m left of the lane centre, deg left of its direction (sign alternates by seed)
OFF_CENTRE_FROM_SEED = 3  # seeds 3, 4 of 5 start the way real runs start
SENSORS = ("vlp16", "os1", "d435", "d455")
CAMERAS = ("d435", "d455")
LIDARS = ("vlp16", "os1")
REDUCED_SENSORS = ("vlp16", "d435", "d455")  # the test-suite matrix (time): the OS1 in the full one
LANES = ("center", "right")
CONTROLLERS = ("nmpc", "segmin")
# NMPC variants of a cell: the thesis' "Input Seg" (rows.input_seg exg, cameras; tables 6.5/6.6
# "Yes" rows), and lanes of rowbag.sim.obstacle_scenes: a low box among grass patches, tall grass
# alone, and the same lane bare (the reference of the tall-grass lane's ω_std)
INPUT_SEG = "input_seg"
SCENE_VARIANTS = {"low_box": ("box_0.20", "grass_patches"), "tall_grass": (None, "tall_grass"), "bare_lane": (None, "none")}
# a LIDAR mounted with roll and pitch (deg; sim.lidar_rpy_deg) on straight and curved rows, centre lane
TILTED = "tilted"
TILTED_RPY_DEG = (2.0, 3.0, 0.0)
VARIANTS = (INPUT_SEG, *SCENE_VARIANTS, TILTED)
SCENE_ROW_LENGTH = 12.0  # m; the obstacle scenes' rows (the body stands 7 m along the lane)


@dataclass(frozen=True)
class Case:
    """One closed-loop run."""

    controller: str  # "nmpc" | "segmin"
    world: str
    sensor: str
    lane: str  # "center" | "right"
    seed: int
    row_length: float  # m
    n_boxes: int = 0  # fruit boxes in the row (target-approach runs)
    odom_drift: bool = False
    start: str = "centred"  # "off_centre": OFF_CENTRE from the lane centre and turned
    variant: str = ""  # "" or one of VARIANTS

    @property
    def sim_world(self) -> str:
        """The simulator's world kind of this case's world."""
        return "straight" if self.world == "real_like" else self.world

    @property
    def name(self) -> str:
        kind = f"-boxes{self.n_boxes}" if self.n_boxes else ""
        start = "-off" if self.start == "off_centre" else ""
        variant = f"-{self.variant}" if self.variant else ""
        return f"{self.controller}-{self.world}-{self.sensor}-{self.lane}{variant}{kind}{start}-s{self.seed}"

    @property
    def group(self) -> tuple[str, ...]:
        return (self.controller, self.world, self.sensor, self.lane) + ((self.variant,) if self.variant else ())


FULL_ROW_LENGTH = 20.0  # m; the simulator's default row (thesis' Gazebo rows: ≈ 20 m at 0.4 m/s)
REDUCED_ROW_LENGTH = 6.0  # m; the test-suite matrix
TARGET_ROW_LENGTH = 16.0  # m; rows with 3-5 fruit boxes need room (boxes from 4 m to L - 3 m)
REDUCED_TARGET_ROW_LENGTH = 12.0  # m; 3 boxes 2.5 m apart


def build_matrix(seeds: int = 5, row_length: float | None = None, reduced: bool = False,
                 worlds: Iterable[str] = ALL_WORLDS, controllers: Iterable[str] = CONTROLLERS,
                 target_runs: bool = True, lanes: Iterable[str] = LANES, variant_runs: bool = True,
                 sensors: Iterable[str] | None = None) -> list[Case]:
    """The navigation matrix plus the target-approach runs, in a fixed order.

    SegMin runs only with camera sensors (it needs a depth image) and in the centre lane (it has
    no lane selection). ``reduced``: one seed per cell (the test-suite matrix). Target runs: NMPC,
    D435, straight rows with 3, 4, 5, 3 boxes (15 in all) and odometry drift; one row when reduced.
    ``worlds`` / ``controllers`` / ``lanes`` / ``sensors`` select cells (matrix order is kept;
    default sensors: ``SENSORS``, reduced ``REDUCED_SENSORS``). Seeds from
    OFF_CENTRE_FROM_SEED on start off the lane centre and turned, as real runs start.
    ``variant_runs`` (NMPC, centre lane): Input Seg on straight and curved rows with each camera
    (reduced: straight only), the scene lanes (low box, tall grass) on the straight world's
    place with every sensor (reduced: VLP-16 and D435), and each LIDAR tilted on its mount
    (``TILTED_RPY_DEG``) on straight and curved rows (reduced: straight, VLP-16).
    """
    if reduced:
        seeds = 1
    if row_length is None:
        row_length = REDUCED_ROW_LENGTH if reduced else FULL_ROW_LENGTH
    controllers = [c for c in CONTROLLERS if c in set(controllers)]
    chosen = set(sensors) if sensors is not None else set(REDUCED_SENSORS if reduced else SENSORS)
    sensor_list = [s for s in SENSORS if s in chosen]
    cases: list[Case] = []
    for world in [w for w in ALL_WORLDS if w in set(worlds)]:
        for lane in [ln for ln in LANES if ln in set(lanes)]:
            for sensor in sensor_list:
                for controller in controllers:
                    if controller == "segmin" and (sensor not in CAMERAS or lane != "center"):
                        continue
                    for seed in range(seeds):
                        cases.append(Case(controller, world, sensor, lane, seed, row_length, start=_start(seed)))
    if variant_runs and "nmpc" in controllers and "center" in set(lanes):
        row_worlds = [w for w in (("straight",) if reduced else ("straight", "curved")) if w in set(worlds)]
        for world in row_worlds:
            for sensor in [c for c in CAMERAS if c in chosen]:
                cases += [Case("nmpc", world, sensor, "center", seed, row_length, variant=INPUT_SEG) for seed in range(seeds)]
        if "straight" in set(worlds):
            for variant in SCENE_VARIANTS:
                for sensor in [s for s in (("vlp16", "d435") if reduced else SENSORS) if s in chosen]:
                    cases += [Case("nmpc", "straight", sensor, "center", seed, SCENE_ROW_LENGTH, variant=variant)
                              for seed in range(seeds)]
        for world in row_worlds:
            for sensor in [s for s in (("vlp16",) if reduced else LIDARS) if s in chosen]:
                cases += [Case("nmpc", world, sensor, "center", seed, row_length, variant=TILTED, start=_start(seed))
                          for seed in range(seeds)]
    if target_runs and "nmpc" in controllers:
        boxes = (3,) if reduced else (3, 4, 5, 3)
        length = max(row_length, REDUCED_TARGET_ROW_LENGTH if reduced else TARGET_ROW_LENGTH)
        for i, n in enumerate(boxes):
            cases.append(Case("nmpc", "straight", "d435", "center", 100 + i, length, n_boxes=n, odom_drift=True))
    return cases



def _start(seed: int) -> str:
    return "off_centre" if seed >= OFF_CENTRE_FROM_SEED else "centred"


def case_dict(case: Case) -> dict[str, Any]:
    return {**asdict(case), "name": case.name}
