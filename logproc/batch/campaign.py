"""Campaign files: one map and many missions, in TOML, validated (unknown keys rejected).

```toml
name = "reef-2024"            # default: the file's stem
recipe = "underwater"         # preset or TOML file (paths are relative to this file)
out_dir = "reef-out"          # default: "<stem>-out" beside this file
chunk_frames = 0              # > 0: cut each mission into runs of N frames (Ray runs them in parallel)
cpus_per_task = 1             # CPUs (= torch threads) per mission or chunk task
gpus_per_task = 0             # Ray: GPUs per task (Ray hides the GPUs from tasks that ask for none)
copy_input = false            # copy every input channel into each output
max_retries = 3               # Ray: retries of a task whose worker died

[map]
recording = "survey.mcap"     # built once into OUT_DIR/map ...
# directory = "maps/reef"     # ... or an existing map directory
poses = "survey.tum"          # optional: map poses from a TUM file (else a topic)

[[missions]]
recording = "dive-01.mcap"
name = "dive-01"              # default: the recording's stem (a folder name under OUT_DIR)
recipe = "underwater-dark"    # default: the campaign's recipe
ground_truth = "dive-01.tum"  # optional: TUM file or a recording with poses
chunk_frames = 200            # default: the campaign's
```

Recording options (``camera_topic``, ``camera_info_topic``, ``calibration``, ``imu_topic``,
``time_range_s = [START, END]``, ``every_nth``, ``max_rate_hz``, ``strict_stamps``,
``imu_extrinsic``; for the map also ``pose_topic``, ``tf_frames = [PARENT, CHILD]`` and
``extrinsic``: ``auto``, ``none``, ``tf:FRAME`` or a file relative to the campaign file) go in
``[map]`` or a mission table.
Missing mission files are not an error here: that mission fails and the others run.
"""

from __future__ import annotations

import hashlib
import json
import re
import tomllib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from logproc.errors import BatchError, RecordingError
from logproc.io.extrinsics import Extrinsic, is_keyword
from logproc.io.recording import ReadOptions
from logproc.recipes import Recipe, load_recipe

#: keys of a ``[map]`` / ``[[missions]]`` table that become :class:`ReadOptions`
_RECORDING_KEYS = (
    "camera_topic",
    "camera_info_topic",
    "calibration",
    "imu_topic",
    "time_range_s",
    "every_nth",
    "max_rate_hz",
    "strict_stamps",
    "imu_extrinsic",
)
_MAP_POSE_KEYS = ("pose_topic", "tf_frames", "poses", "extrinsic")
_TOP_KEYS = (
    "name", "description", "recipe", "out_dir", "chunk_frames", "cpus_per_task", "gpus_per_task",
    "copy_input", "max_retries", "map", "missions",
)
_MAP_KEYS = ("recording", "directory", *_MAP_POSE_KEYS, *_RECORDING_KEYS)
_MISSION_KEYS = ("name", "recording", "recipe", "ground_truth", "chunk_frames", *_RECORDING_KEYS)
#: mission names become folder names next to ``map`` and ``summary.*``
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]*$")
_RESERVED = ("map",)


@dataclass(frozen=True)
class MapSpec:
    """Where the map comes from: a posed recording to build once, or a finished map folder."""

    recording: Path | None
    directory: Path | None
    options: ReadOptions = field(default_factory=ReadOptions)


@dataclass(frozen=True)
class MissionSpec:
    name: str
    recording: Path
    recipe: Recipe
    ground_truth: Path | None
    options: ReadOptions
    chunk_frames: int


@dataclass(frozen=True)
class Campaign:
    path: Path
    name: str
    description: str
    recipe: Recipe
    out_dir: Path
    map: MapSpec
    missions: tuple[MissionSpec, ...]
    chunk_frames: int = 0
    cpus_per_task: int = 1
    gpus_per_task: float = 0.0
    copy_input: bool = False
    max_retries: int = 3


def load_campaign(path: str | Path) -> Campaign:
    """Read and validate a campaign file (BatchError naming the file and the key)."""
    path = Path(path)
    if not path.is_file():
        raise BatchError("campaign file not found", path=path, hint="give a TOML campaign file")
    try:
        data = tomllib.loads(path.read_text())
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as err:
        raise BatchError(f"cannot read campaign: {err}", path=path) from err
    # Absolute: on a cluster, workers run in other folders (and on other machines).
    base = path.resolve().parent
    check = _Checker(path)
    check.keys(data, _TOP_KEYS, "top level")
    recipe_name = check.typed(data, "recipe", str, "top level", "default")
    recipe = _recipe(recipe_name, base)
    chunk_frames = check.count(data, "chunk_frames", "top level", 0, minimum=0)
    missions_data = data.get("missions")
    if not isinstance(missions_data, list) or not missions_data:
        raise BatchError(
            "no missions", path=path, hint="add one [[missions]] table per mission recording"
        )
    map_data = data.get("map")
    if not isinstance(map_data, dict):
        raise BatchError(
            "no [map] table", path=path, hint="add [map] with recording = ... or directory = ..."
        )
    missions: list[MissionSpec] = []
    for i, table in enumerate(missions_data):
        where = f"[[missions]] #{i + 1}"
        if not isinstance(table, dict):
            raise BatchError(f"{where} must be a table", path=path)
        missions.append(_mission(check, table, where, base, recipe, recipe_name, chunk_frames))
    names = [m.name for m in missions]
    for name in names:
        if names.count(name) > 1:
            raise BatchError(
                f"two missions are named {name!r}", path=path,
                hint="give each [[missions]] table a distinct name = ...",
            )
    default_out = base / f"{path.stem}-out"
    out_dir = check.typed(data, "out_dir", str, "top level", "")
    return Campaign(
        path=path,
        name=check.typed(data, "name", str, "top level", path.stem),
        description=check.typed(data, "description", str, "top level", ""),
        recipe=recipe,
        out_dir=(base / out_dir) if out_dir else default_out,
        map=_map(check, map_data, base),
        missions=tuple(missions),
        chunk_frames=chunk_frames,
        cpus_per_task=check.count(data, "cpus_per_task", "top level", 1, minimum=1),
        gpus_per_task=_gpus(check, data),
        copy_input=check.typed(data, "copy_input", bool, "top level", False),
        max_retries=check.count(data, "max_retries", "top level", 3, minimum=0),
    )


class _Checker:
    """Key and type checks with one-line errors naming the file, the table and the key."""

    def __init__(self, path: Path) -> None:
        self.path = path

    def keys(self, table: Mapping[str, Any], valid: tuple[str, ...], where: str) -> None:
        unknown = sorted(set(table) - set(valid))
        if unknown:
            raise BatchError(
                f"unknown key {unknown[0]!r} at {where}", path=self.path,
                hint=f"valid keys: {', '.join(sorted(valid))}",
            )

    def typed(
        self, table: Mapping[str, Any], key: str, kind: type | tuple[type, ...], where: str, default: Any
    ) -> Any:
        if key not in table:
            return default
        value = table[key]
        # bool is an int in Python: a count given as `true` is a mistake
        if not isinstance(value, kind) or (kind is not bool and isinstance(value, bool)):
            kinds = kind if isinstance(kind, tuple) else (kind,)
            raise BatchError(
                f"{key!r} at {where} must be a {' or '.join(k.__name__ for k in kinds)}, "
                f"got {type(value).__name__} {value!r}",
                path=self.path,
            )
        return value

    def count(self, table: Mapping[str, Any], key: str, where: str, default: int, *, minimum: int) -> int:
        value = int(self.typed(table, key, int, where, default))
        if value < minimum:
            raise BatchError(f"{key!r} at {where} must be >= {minimum}, got {value}", path=self.path)
        return value

    def path_of(self, table: Mapping[str, Any], key: str, where: str, base: Path) -> Path | None:
        value = self.typed(table, key, str, where, None)
        if value is None:
            return None
        if not value:
            raise BatchError(f"{key!r} at {where} is empty", path=self.path)
        return base / str(value)

    def pair(self, table: Mapping[str, Any], key: str, where: str, kind: tuple[type, ...]) -> list[Any] | None:
        value = table.get(key)
        if value is None:
            return None
        if (
            not isinstance(value, list)
            or len(value) != 2
            or not all(isinstance(v, kind) and not isinstance(v, bool) for v in value)
        ):
            raise BatchError(f"{key!r} at {where} must be a list of two values, got {value!r}", path=self.path)
        return value


def _gpus(check: _Checker, data: Mapping[str, Any]) -> float:
    value = float(check.typed(data, "gpus_per_task", (int, float), "top level", 0.0))
    if value < 0:
        raise BatchError(f"'gpus_per_task' must be >= 0, got {value}", path=check.path)
    return value


def _recipe(name: str, base: Path) -> Recipe:
    # A path relative to the campaign file; otherwise a preset name.
    local = base / name
    return load_recipe(local if name.endswith(".toml") or local.is_file() else name)


def _options(check: _Checker, table: Mapping[str, Any], where: str, base: Path) -> ReadOptions:
    from logproc.io.pose_files import parse_seconds

    start = end = None
    time_range = check.pair(table, "time_range_s", where, (int, float, str))
    if time_range is not None:
        try:
            start, end = (parse_seconds(str(v)) for v in time_range)
        except ValueError as err:
            raise BatchError(f"'time_range_s' at {where}: {err}", path=check.path) from err
    tf = check.pair(table, "tf_frames", where, (str,))
    max_rate = check.typed(table, "max_rate_hz", (int, float), where, None)
    return ReadOptions(
        camera_topic=check.typed(table, "camera_topic", str, where, None),
        camera_info_topic=check.typed(table, "camera_info_topic", str, where, None),
        calibration_file=check.path_of(table, "calibration", where, base),
        imu_topic=check.typed(table, "imu_topic", str, where, None),
        pose_topic=check.typed(table, "pose_topic", str, where, None),
        pose_file=check.path_of(table, "poses", where, base),
        tf_frames=(tf[0], tf[1]) if tf else None,
        start_ns=start,
        end_ns=end,
        every_nth=check.count(table, "every_nth", where, 1, minimum=1),
        max_rate_hz=None if max_rate is None else float(max_rate),
        strict_stamps=check.typed(table, "strict_stamps", bool, where, False),
        extrinsic=_extrinsic(check, table, "extrinsic", where, base),
        imu_extrinsic=_extrinsic(check, table, "imu_extrinsic", where, base),
    )


def _extrinsic(check: _Checker, table: Mapping[str, Any], key: str, where: str, base: Path) -> Extrinsic:
    """``auto`` / ``none`` / ``tf:FRAME``, or an extrinsic file relative to the campaign file."""
    value = check.typed(table, key, str, where, None)
    if value is None:
        return Extrinsic()
    try:
        return Extrinsic.parse(value if is_keyword(value) else base / value, key)
    except RecordingError as err:
        raise BatchError(f"{key!r} at {where}: {err.one_line()}", path=check.path) from err


def _map(check: _Checker, table: Mapping[str, Any], base: Path) -> MapSpec:
    check.keys(table, _MAP_KEYS, "[map]")
    recording = check.path_of(table, "recording", "[map]", base)
    directory = check.path_of(table, "directory", "[map]", base)
    if (recording is None) == (directory is None):
        raise BatchError(
            "[map] needs exactly one of recording = ... (a posed recording to build the map "
            "from) or directory = ... (an existing map)", path=check.path,
        )
    return MapSpec(recording, directory, _options(check, table, "[map]", base))


def _mission(
    check: _Checker, table: Mapping[str, Any], where: str, base: Path, recipe: Recipe,
    recipe_name: str, chunk_frames: int,
) -> MissionSpec:
    check.keys(table, _MISSION_KEYS, where)
    recording = check.path_of(table, "recording", where, base)
    if recording is None:
        raise BatchError(f"{where} has no recording = ...", path=check.path)
    name = check.typed(table, "name", str, where, recording.stem)
    where = f"mission {name!r}"
    if not _NAME.match(name) or name in _RESERVED:
        raise BatchError(
            f"{where}: the name must be a plain folder name (letters, digits, '_', '.', '-'), not "
            f"{', '.join(repr(r) for r in _RESERVED)}", path=check.path, hint="set name = ...",
        )
    mission_recipe = check.typed(table, "recipe", str, where, None)
    return MissionSpec(
        name=name,
        recording=recording,
        recipe=recipe if mission_recipe in (None, recipe_name) else _recipe(mission_recipe, base),
        ground_truth=check.path_of(table, "ground_truth", where, base),
        options=_options(check, table, where, base),
        chunk_frames=check.count(table, "chunk_frames", where, chunk_frames, minimum=0),
    )


def file_identity(path: Path) -> dict[str, Any]:
    """Cheap identity of an input (resolved path, size, mtime): a changed file is redone.
    Hashing dozens of hour-long recordings on every rerun would cost more than it saves."""
    path = Path(path)
    try:
        st = path.stat()
    except OSError:
        return {"path": str(path.resolve()), "missing": True}
    if path.is_dir():
        files = sorted(p for p in path.rglob("*") if p.is_file())
        return {
            "path": str(path.resolve()),
            "files": [[str(p.relative_to(path)), p.stat().st_size, p.stat().st_mtime_ns] for p in files],
        }
    return {"path": str(path.resolve()), "size": st.st_size, "mtime_ns": st.st_mtime_ns}


def mission_fingerprint(
    mission: MissionSpec, map_fingerprint: str, *, copy_input: bool,
    identity: Callable[[Path], dict[str, Any]] = file_identity,
) -> str:
    """What the mission's output depends on: input, recipe, map, options, ground truth.
    Not ``chunk_frames`` (chunked and whole runs give the same output) nor the executor."""
    opts = mission.options
    doc: dict[str, Any] = {
        "mission": identity(mission.recording),
        "recipe": mission.recipe.to_dict(),
        "map": map_fingerprint,
        "options": {
            "camera_topic": opts.camera_topic,
            "camera_info_topic": opts.camera_info_topic,
            "calibration": None if opts.calibration_file is None else identity(opts.calibration_file),
            "imu_topic": opts.imu_topic,
            "start_ns": opts.start_ns,
            "end_ns": opts.end_ns,
            "every_nth": opts.every_nth,
            "max_rate_hz": opts.max_rate_hz,
            "strict_stamps": opts.strict_stamps,
        },
        "ground_truth": None if mission.ground_truth is None else identity(mission.ground_truth),
        "copy_input": copy_input,
    }
    imu_extrinsic = opts.imu_extrinsic
    if imu_extrinsic.mode != "auto":  # (left out when auto: earlier runs keep their identity)
        doc["options"]["imu_extrinsic"] = (
            identity(imu_extrinsic.path) if imu_extrinsic.path is not None else imu_extrinsic.describe()
        )
    text = json.dumps(doc, sort_keys=True, default=list)
    return hashlib.sha256(text.encode()).hexdigest()[:16]
