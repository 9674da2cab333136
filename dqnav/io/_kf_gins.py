"""KF-GINS' files besides its IMU log: the YAML configuration, and the navigation result, IMU
error and STD outputs (written as KF-GINS writes them, read back; ``truth.nav`` references
have the navigation result's layout).

Layouts and units as KF-GINS' source (``src/kf_gins.cpp``, ``src/fileio/filesaver.cc``) and
README define them; docs/data.md, "KF-GINS configurations and outputs", lists every key
and column. Values in dqnav's objects are SI (rad/s, m/s², rad/√s, m/s/√s, s, scale factors
as fractions), except latitude/longitude and roll/pitch/yaw, which stay in degrees as
everywhere in dqnav (``rph``).
"""

from __future__ import annotations

import dataclasses
import math
import os

import numpy as np

from .. import units
from .._checks import check_int
from ._errors import LogError
from ._text import TextTable
from ._write import atomic_output, format_rows

__all__ = [
    "KfGinsConfig",
    "read_kf_gins_config",
    "KfGinsNav",
    "KfGinsImuError",
    "KfGinsStd",
    "read_kf_gins_nav",
    "read_kf_gins_imu_error",
    "read_kf_gins_std",
    "KfGinsWriter",
    "write_kf_gins_nav",
    "write_kf_gins_imu_error",
    "write_kf_gins_std",
    "KF_GINS_OUTPUTS",
]

_WEEK = 604800  # seconds in a GPS week: KF-GINS refuses processing times beyond it

KF_GINS_OUTPUTS = {
    "nav": "KF_GINS_Navresult.nav",
    "imu_error": "KF_GINS_IMU_ERR.txt",
    "std": "KF_GINS_STD.txt",
}

# ---------------------------------------------------------------------------------------
# the configuration


@dataclasses.dataclass(frozen=True)
class KfGinsConfig:
    """Everything KF-GINS reads from its YAML configuration, in dqnav's units.

    Vectors are (3,) float64 arrays. Paths are as written (KF-GINS opens them relative to
    the directory it runs in; :meth:`resolve` makes them relative to the config's folder).

    Attributes:
        path: the configuration file.
        imupath, gnsspath, outputpath: ``imupath``, ``gnsspath``, ``outputpath``.
        imudatalen: ``imudatalen``, columns of the IMU file (7, or 8 with an odometer).
        imudatarate: ``imudatarate``, Hz.
        starttime: ``starttime``, GPS seconds of week.
        endtime: ``endtime``, GPS seconds of week, or None for KF-GINS' ``-1`` (any negative
            value: to the end of the IMU file).
        initial_lla: ``initpos``: latitude, longitude (degrees), ellipsoidal height (m).
        initial_velocity_ned: ``initvel``, m/s north, east, down.
        initial_rph: ``initatt``, roll, pitch, yaw (degrees; z-y-x Euler angles).
        initial_gyro_bias: ``initgyrbias`` (°/h) in rad/s; initial_accel_bias:
            ``initaccbias`` (mGal) in m/s²; initial_gyro_scale, initial_accel_scale:
            ``initgyrscale``, ``initaccscale`` (ppm) as fractions. Body axes x, y, z (FRD).
        initial_position_sd: ``initposstd``, m north, east, down; initial_velocity_sd:
            ``initvelstd``, m/s; initial_rph_sd: ``initattstd``, degrees.
        initial_gyro_bias_sd, initial_accel_bias_sd, initial_gyro_scale_sd,
            initial_accel_scale_sd: ``initbgstd`` (°/h → rad/s), ``initbastd`` (mGal →
            m/s²), ``initsgstd``, ``initsastd`` (ppm → 1); when a key is absent, KF-GINS
            (and this reader) takes ``imunoise``'s ``gbstd``, ``abstd``, ``gsstd``, ``asstd``.
        gyro_noise: ``imunoise.arw`` (°/√h) in rad/√s; accel_noise: ``imunoise.vrw``
            (m/s/√h) in m/s/√s.
        gyro_bias_sd, accel_bias_sd: ``imunoise.gbstd`` (°/h → rad/s), ``imunoise.abstd``
            (mGal → m/s²): steady 1σ of the first-order Gauss–Markov biases.
        gyro_scale_sd, accel_scale_sd: ``imunoise.gsstd``, ``imunoise.asstd`` (ppm → 1),
            the same for the scale factors.
        correlation_time: ``imunoise.corrtime`` (h) in s, of all four Gauss–Markov processes.
        antenna_lever: ``antlever``, m in the body frame (forward, right, down).
        extra: top-level keys KF-GINS does not read, as written (e.g. odometer settings of
            forks of KF-GINS).
    """

    path: str
    imupath: str
    gnsspath: str
    outputpath: str
    imudatalen: int
    imudatarate: float
    starttime: float
    endtime: float | None
    initial_lla: np.ndarray
    initial_velocity_ned: np.ndarray
    initial_rph: np.ndarray
    initial_gyro_bias: np.ndarray
    initial_accel_bias: np.ndarray
    initial_gyro_scale: np.ndarray
    initial_accel_scale: np.ndarray
    initial_position_sd: np.ndarray
    initial_velocity_sd: np.ndarray
    initial_rph_sd: np.ndarray
    initial_gyro_bias_sd: np.ndarray
    initial_accel_bias_sd: np.ndarray
    initial_gyro_scale_sd: np.ndarray
    initial_accel_scale_sd: np.ndarray
    gyro_noise: np.ndarray
    accel_noise: np.ndarray
    gyro_bias_sd: np.ndarray
    accel_bias_sd: np.ndarray
    gyro_scale_sd: np.ndarray
    accel_scale_sd: np.ndarray
    correlation_time: float
    antenna_lever: np.ndarray
    extra: dict = dataclasses.field(default_factory=dict)

    def resolve(self, name: str) -> str:
        """``imupath``, ``gnsspath`` or ``outputpath`` relative to the config file's folder
        (an absolute path as it is)."""
        if name not in ("imupath", "gnsspath", "outputpath"):
            raise ValueError(f"name must be 'imupath', 'gnsspath' or 'outputpath', got {name!r}")
        p = getattr(self, name)
        return p if os.path.isabs(p) else os.path.join(os.path.dirname(self.path), p)


# Keys KF-GINS reads (src/kf_gins.cpp): required unless marked optional.
_TOP = (
    "imupath",
    "gnsspath",
    "outputpath",
    "imudatalen",
    "imudatarate",
    "starttime",
    "endtime",
    "initpos",
    "initvel",
    "initatt",
    "initgyrbias",
    "initaccbias",
    "initgyrscale",
    "initaccscale",
    "initposstd",
    "initvelstd",
    "initattstd",
    "imunoise",
    "antlever",
)
_OPTIONAL = ("initbgstd", "initbastd", "initsgstd", "initsastd")
_NOISE = ("arw", "vrw", "gbstd", "abstd", "gsstd", "asstd", "corrtime")


def _yaml():
    try:
        import yaml
    except ImportError:  # pragma: no cover - PyYAML is in the io and test extras
        raise ImportError("reading KF-GINS configs needs PyYAML (pip install pyyaml)") from None
    return yaml


class _Config:
    """The parsed YAML with each key's line, and typed getters that name the line."""

    def __init__(self, path):
        yaml = _yaml()
        self.path = path
        if not os.path.isfile(path):
            raise LogError(path, None, "no such file")
        with open(path, "rb") as f:
            raw = f.read()
        if b"\x00" in raw:
            raise LogError(path, None, "binary data (a NUL byte), not a YAML configuration")
        try:
            text = raw.decode("utf-8")
        except UnicodeDecodeError as e:
            line = raw[: e.start].count(b"\n") + 1
            raise LogError(path, line, "not UTF-8 text, not a YAML configuration") from None
        try:
            node = yaml.compose(text, Loader=yaml.SafeLoader)
            data = yaml.safe_load(text)
        except yaml.YAMLError as e:
            mark = getattr(e, "problem_mark", None)
            problem = getattr(e, "problem", None) or str(e).splitlines()[0]
            line = None if mark is None else mark.line + 1
            raise LogError(path, line, f"not valid YAML: {problem}") from None
        if data is None:
            raise LogError(path, None, "empty configuration (no keys)")
        if not isinstance(data, dict):
            raise LogError(path, 1, "a KF-GINS configuration is a mapping of keys (key: value)")
        self.data = data
        self.lines = {}
        self._index(node, ())

    def _index(self, node, prefix):
        seen = {}
        for k, v in node.value:
            key = prefix + (str(k.value),)
            line = k.start_mark.line + 1
            if key in seen:
                raise LogError(
                    self.path,
                    line,
                    f"key {'.'.join(key)!r} given twice (first on line {seen[key]}): which one "
                    "is meant?",
                )
            seen[key] = line
            self.lines[key] = line
            if v.tag.endswith(":map") and hasattr(v, "value") and isinstance(v.value, list):
                self._index(v, key)

    def has(self, *key):
        d = self.data
        for k in key:
            if not isinstance(d, dict) or k not in d:
                return False
            d = d[k]
        return True

    def raw(self, *key):
        if not self.has(*key):
            parent = key[:-1]
            where = self.lines.get(parent) if parent else None
            inside = f" under {'.'.join(parent)!r}" if parent else ""
            raise LogError(
                self.path, where, f"missing key {key[-1]!r}{inside}: KF-GINS requires it"
            )
        d = self.data
        for k in key:
            d = d[k]
        return d

    def fail(self, key, problem):
        return LogError(self.path, self.lines.get(key), f"{'.'.join(key)}: {problem}")

    def number(self, *key):
        v = self.raw(*key)
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise self.fail(key, f"{v!r} is not a number")
        if not math.isfinite(v):
            raise self.fail(key, f"{v!r} is not finite")
        return float(v)

    def integer(self, *key):
        v = self.raw(*key)
        if isinstance(v, bool) or not isinstance(v, int):
            raise self.fail(key, f"{v!r} is not an integer")
        return int(v)

    def string(self, *key):
        v = self.raw(*key)
        if v is None:
            return ""
        if isinstance(v, (dict, list)):
            raise self.fail(key, f"{v!r} is not a path")
        return str(v)

    def vector(self, *key, nonnegative=False):
        v = self.raw(*key)
        ok = (
            isinstance(v, list)
            and len(v) == 3
            and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v)
        )
        if not ok:
            raise self.fail(key, f"{v!r} is not a list of 3 numbers [x, y, z]")
        a = np.array(v, dtype=np.float64)
        if not np.isfinite(a).all():
            raise self.fail(key, f"{v!r}: every value must be finite")
        if nonnegative and (a < 0).any():
            raise self.fail(key, f"{v!r}: a standard deviation cannot be negative")
        return a


def read_kf_gins_config(path) -> KfGinsConfig:
    """Read a KF-GINS YAML configuration (every key KF-GINS reads), converted to SI.

    Keys and units: :class:`KfGinsConfig`. Missing required keys, values of the wrong kind
    or length, non-finite or negative standard deviations, a latitude beyond ±90°, a
    non-positive ``imudatarate`` or ``corrtime``, and processing times KF-GINS would refuse
    (``starttime`` outside a week, ``endtime`` before it) raise :class:`LogError` naming the
    file and the key's line; so do YAML syntax errors and duplicated keys.
    """
    path = os.fspath(path)
    c = _Config(path)
    imudatalen = c.integer("imudatalen")
    if imudatalen < 7:
        raise c.fail(("imudatalen",), f"{imudatalen}: a KF-GINS IMU file has at least 7 columns")
    rate = c.number("imudatarate")
    if rate <= 0:
        raise c.fail(("imudatarate",), f"{rate!r} Hz: the IMU data rate must be positive")
    start = c.number("starttime")
    end = c.number("endtime")
    if not 0 <= start <= _WEEK:
        raise c.fail(("starttime",), f"{start!r} is not a GPS second of week (0 … 604800)")
    if end >= 0 and (end > _WEEK or end < start):
        raise c.fail(
            ("endtime",),
            f"{end!r}: the end must be a second of week ≥ starttime {start!r} (or -1: to the "
            "end of the IMU file)",
        )
    lla = c.vector("initpos")
    if abs(lla[0]) > 90:
        raise c.fail(("initpos",), f"latitude {lla[0]!r} is beyond ±90 degrees")
    if not isinstance(c.raw("imunoise"), dict):
        raise c.fail(
            ("imunoise",), "must be a mapping of arw, vrw, gbstd, abstd, gsstd, asstd, corrtime"
        )
    noise = {k: c.vector("imunoise", k, nonnegative=True) for k in _NOISE if k != "corrtime"}
    corr = c.number("imunoise", "corrtime")
    if corr <= 0:
        raise c.fail(("imunoise", "corrtime"), f"{corr!r} h: the correlation time must be positive")
    defaults = {
        "initbgstd": "gbstd",
        "initbastd": "abstd",
        "initsgstd": "gsstd",
        "initsastd": "asstd",
    }
    init_sd = {
        k: c.vector(k, nonnegative=True) if c.has(k) else noise[defaults[k]] for k in _OPTIONAL
    }
    deg_h = lambda a: units.to_si(a, "deg/h")
    mgal = lambda a: units.to_si(a, "mGal")
    ppm = lambda a: units.to_si(a, "ppm")
    known = set(_TOP) | set(_OPTIONAL)
    return KfGinsConfig(
        path=path,
        imupath=c.string("imupath"),
        gnsspath=c.string("gnsspath"),
        outputpath=c.string("outputpath"),
        imudatalen=imudatalen,
        imudatarate=rate,
        starttime=start,
        endtime=None if end < 0 else end,
        initial_lla=lla,
        initial_velocity_ned=c.vector("initvel"),
        initial_rph=c.vector("initatt"),
        initial_gyro_bias=deg_h(c.vector("initgyrbias")),
        initial_accel_bias=mgal(c.vector("initaccbias")),
        initial_gyro_scale=ppm(c.vector("initgyrscale")),
        initial_accel_scale=ppm(c.vector("initaccscale")),
        initial_position_sd=c.vector("initposstd", nonnegative=True),
        initial_velocity_sd=c.vector("initvelstd", nonnegative=True),
        initial_rph_sd=c.vector("initattstd", nonnegative=True),
        initial_gyro_bias_sd=deg_h(init_sd["initbgstd"]),
        initial_accel_bias_sd=mgal(init_sd["initbastd"]),
        initial_gyro_scale_sd=ppm(init_sd["initsgstd"]),
        initial_accel_scale_sd=ppm(init_sd["initsastd"]),
        gyro_noise=units.to_si(noise["arw"], "deg/sqrt(h)"),
        accel_noise=units.to_si(noise["vrw"], "m/s/sqrt(h)"),
        gyro_bias_sd=deg_h(noise["gbstd"]),
        accel_bias_sd=mgal(noise["abstd"]),
        gyro_scale_sd=ppm(noise["gsstd"]),
        accel_scale_sd=ppm(noise["asstd"]),
        correlation_time=units.to_si(corr, "h"),
        antenna_lever=c.vector("antlever"),
        extra={k: v for k, v in c.data.items() if k not in known},
    )


# ---------------------------------------------------------------------------------------
# outputs: columns, conversions

# kind -> [(field, width, SI → file unit)]; "week" is the constant column of the nav file.
_DEG_H = lambda a: units.from_si(a, "deg/h")
_MGAL = lambda a: units.from_si(a, "mGal")
_PPM = lambda a: units.from_si(a, "ppm")
_SAME = lambda a: a
_LAYOUT = {
    "nav": [
        ("time", 1, _SAME),
        ("lla", 3, _SAME),
        ("velocity_ned", 3, _SAME),
        ("rph", 3, _SAME),
    ],
    "imu_error": [
        ("time", 1, _SAME),
        ("gyro_bias", 3, _DEG_H),
        ("accel_bias", 3, _MGAL),
        ("gyro_scale", 3, _PPM),
        ("accel_scale", 3, _PPM),
    ],
    "std": [
        ("time", 1, _SAME),
        ("position_sd", 3, _SAME),
        ("velocity_sd", 3, _SAME),
        ("rph_sd", 3, _SAME),
        ("gyro_bias_sd", 3, _DEG_H),
        ("accel_bias_sd", 3, _MGAL),
        ("gyro_scale_sd", 3, _PPM),
        ("accel_scale_sd", 3, _PPM),
    ],
}
_NCOLS = {"nav": 11, "imu_error": 13, "std": 22}
FORMAT = "%-15.9f "  # KF-GINS' FileSaver: every value "%-15.9lf ", then "\n"


class KfGinsWriter:
    """One KF-GINS output file, written block by block as KF-GINS writes it: every value as
    ``%-15.9f`` followed by a space, one row per line; atomically (a temporary file beside
    ``path``, renamed when the ``with`` block ends without an exception).

    Args:
        path: the output file (KF-GINS' names: :data:`KF_GINS_OUTPUTS`).
        kind: ``"nav"`` (week, time, lat, lon, h, vN, vE, vD, roll, pitch, yaw: 11 columns),
            ``"imu_error"`` (time, gyro bias °/h, accel bias mGal, gyro scale ppm, accel scale
            ppm: 13) or ``"std"`` (time, position sd m NED, velocity sd m/s NED, attitude sd
            deg, gyro bias sd °/h, accel bias sd mGal, gyro and accel scale sd ppm: 22).
        week: the nav file's first column (KF-GINS itself writes 0 there).

    :meth:`write` takes the fields of its kind by keyword, SI (see :func:`write_kf_gins_nav`,
    :func:`write_kf_gins_imu_error`, :func:`write_kf_gins_std`), m rows at a time.
    """

    def __init__(self, path, kind: str, *, week: int = 0):
        if kind not in _LAYOUT:
            raise ValueError(f"kind must be one of {tuple(_LAYOUT)}, got {kind!r}")
        week = check_int(week, "week", minimum=0)
        self.path, self.kind, self.week = os.fspath(path), kind, week
        self.rows = 0
        self._f = None

    def __enter__(self):
        self._ctx = atomic_output(self.path, "w")
        self._f = self._ctx.__enter__()
        return self

    def write(self, **fields):
        if self._f is None:
            raise RuntimeError("KfGinsWriter.write is called inside its with block")
        layout = _LAYOUT[self.kind]
        names = [n for n, _, _ in layout]
        if set(fields) != set(names):
            missing = sorted(set(names) - set(fields))
            extra = sorted(set(fields) - set(names))
            raise TypeError(
                f"a KF-GINS {self.kind} row needs {', '.join(names)}"
                + (f"; missing {', '.join(missing)}" if missing else "")
                + (f"; unknown {', '.join(extra)}" if extra else "")
            )
        time = np.asarray(fields["time"], dtype=np.float64)
        if time.ndim != 1:
            raise ValueError(f"time must have shape (m,), got {time.shape}")
        m = len(time)
        cols = [] if self.kind != "nav" else [np.full((m, 1), float(self.week))]
        for name, width, conv in layout:
            a = np.asarray(fields[name], dtype=np.float64)
            want = (m,) if width == 1 else (m, width)
            if a.shape != want:
                raise ValueError(f"{name} must have shape {want} (m = len(time)), got {a.shape}")
            if not np.isfinite(a).all():
                i = int(np.argwhere(~np.isfinite(a.reshape(m, -1)))[0, 0])
                raise ValueError(f"{name} of row {i} is not finite: nothing is written")
            cols.append(np.asarray(conv(a), dtype=np.float64).reshape(m, width))
        rows = np.hstack(cols) if cols else np.zeros((0, _NCOLS[self.kind]))
        self._f.write(format_rows(rows, FORMAT, ""))
        self.rows += m

    def __exit__(self, *exc):
        try:
            return self._ctx.__exit__(*exc)
        finally:
            self._f = None


def write_kf_gins_nav(path, time, lla, velocity_ned, rph, *, week: int = 0):
    """KF-GINS' navigation result (``KF_GINS_Navresult.nav``; also ``truth.nav``'s layout).

    Args: time (m,) GPS seconds of week; lla (m, 3) degrees, degrees, m; velocity_ned (m, 3)
    m/s; rph (m, 3) roll, pitch, yaw in degrees; week: the first column (KF-GINS writes 0).
    """
    with KfGinsWriter(path, "nav", week=week) as w:
        w.write(time=time, lla=lla, velocity_ned=velocity_ned, rph=rph)


def write_kf_gins_imu_error(path, time, gyro_bias, accel_bias, gyro_scale, accel_scale):
    """KF-GINS' IMU error file (``KF_GINS_IMU_ERR.txt``) from SI values: gyro_bias (m, 3)
    rad/s (written in °/h), accel_bias m/s² (mGal), gyro_scale and accel_scale as fractions
    (ppm); body axes x, y, z."""
    with KfGinsWriter(path, "imu_error") as w:
        w.write(
            time=time,
            gyro_bias=gyro_bias,
            accel_bias=accel_bias,
            gyro_scale=gyro_scale,
            accel_scale=accel_scale,
        )


def write_kf_gins_std(
    path,
    time,
    position_sd,
    velocity_sd,
    rph_sd,
    gyro_bias_sd,
    accel_bias_sd,
    gyro_scale_sd,
    accel_scale_sd,
):
    """KF-GINS' STD file (``KF_GINS_STD.txt``): position_sd (m, 3) m NED, velocity_sd m/s
    NED, rph_sd degrees, gyro_bias_sd rad/s (written in °/h), accel_bias_sd m/s² (mGal),
    gyro_scale_sd and accel_scale_sd as fractions (ppm)."""
    with KfGinsWriter(path, "std") as w:
        w.write(
            time=time,
            position_sd=position_sd,
            velocity_sd=velocity_sd,
            rph_sd=rph_sd,
            gyro_bias_sd=gyro_bias_sd,
            accel_bias_sd=accel_bias_sd,
            gyro_scale_sd=gyro_scale_sd,
            accel_scale_sd=accel_scale_sd,
        )


# ---------------------------------------------------------------------------------------
# outputs read back


@dataclasses.dataclass(frozen=True)
class KfGinsNav:
    """A KF-GINS navigation result or ``truth.nav`` reference, m rows.

    Attributes: week (m,) int64 (KF-GINS' own results hold 0); time (m,) GPS seconds of
    week; lla (m, 3) degrees, degrees, m (ellipsoidal); velocity_ned (m, 3) m/s; rph (m, 3)
    roll, pitch, yaw in degrees; lines (m,) int64 line numbers; path.
    """

    week: np.ndarray
    time: np.ndarray
    lla: np.ndarray
    velocity_ned: np.ndarray
    rph: np.ndarray
    lines: np.ndarray
    path: str


@dataclasses.dataclass(frozen=True)
class KfGinsImuError:
    """A KF-GINS IMU error file in SI: time (m,) s; gyro_bias (m, 3) rad/s; accel_bias
    (m, 3) m/s²; gyro_scale, accel_scale (m, 3) fractions; lines; path."""

    time: np.ndarray
    gyro_bias: np.ndarray
    accel_bias: np.ndarray
    gyro_scale: np.ndarray
    accel_scale: np.ndarray
    lines: np.ndarray
    path: str


@dataclasses.dataclass(frozen=True)
class KfGinsStd:
    """A KF-GINS STD file: time (m,) s; position_sd (m, 3) m NED; velocity_sd m/s NED;
    rph_sd degrees; gyro_bias_sd rad/s; accel_bias_sd m/s²; gyro_scale_sd, accel_scale_sd
    fractions; lines; path."""

    time: np.ndarray
    position_sd: np.ndarray
    velocity_sd: np.ndarray
    rph_sd: np.ndarray
    gyro_bias_sd: np.ndarray
    accel_bias_sd: np.ndarray
    gyro_scale_sd: np.ndarray
    accel_scale_sd: np.ndarray
    lines: np.ndarray
    path: str


_DESCRIBE = {
    "nav": "week, time, lat, lon, h, vN, vE, vD, roll, pitch, yaw",
    "imu_error": "time, gyro bias xyz, accel bias xyz, gyro scale xyz, accel scale xyz",
    "std": "time and 21 standard deviations",
}


def _read_output(path, kind, chunk_rows):
    """Rows of a KF-GINS output file, checked: column count, finite, time increasing."""
    path = os.fspath(path)
    table = TextTable(path, header=False, block_lines=chunk_rows)
    n = _NCOLS[kind]
    tcol = 1 if kind == "nav" else 0
    values, lines = [], []
    prev = None
    for v, ln in table.blocks():
        if table.ncols != n:
            raise LogError(
                path,
                int(ln[0]),
                f"{table.ncols} columns; a KF-GINS {kind} file has {n} ({_DESCRIBE[kind]})",
            )
        bad = ~np.isfinite(v)
        if bad.any():
            i, j = np.argwhere(bad)[0]
            raise LogError(
                path, int(ln[i]), f"column {j + 1} is {float(v[i, j])}: every value must be finite"
            )
        t = v[:, tcol] if prev is None else np.concatenate([[prev[0]], v[:, tcol]])
        d = np.diff(t)
        if (d <= 0).any():
            k = int(np.argmax(d <= 0))
            r = k + (0 if prev is not None else 1)
            what = "repeats" if d[k] == 0 else "is before"
            raise LogError(
                path,
                int(ln[r]),
                f"time {float(t[k + 1])!r} {what} the previous row's {float(t[k])!r}: time "
                "must increase strictly",
            )
        if kind == "nav":
            lat = v[:, 2]
            if (np.abs(lat) > 90).any():
                i = int(np.argmax(np.abs(lat) > 90))
                raise LogError(
                    path, int(ln[i]), f"latitude {float(lat[i])!r} is beyond ±90 degrees"
                )
            wk = v[:, 0]
            if ((wk < 0) | (wk != np.round(wk))).any():
                i = int(np.argmax((wk < 0) | (wk != np.round(wk))))
                raise LogError(path, int(ln[i]), f"GPS week {float(wk[i])!r} is not a week number")
        if kind == "std" and (v[:, 1:] < 0).any():
            i, j = np.argwhere(v[:, 1:] < 0)[0]
            raise LogError(
                path,
                int(ln[i]),
                f"column {j + 2} is {float(v[i, j + 1])!r}: a standard deviation cannot be "
                "negative",
            )
        prev = (float(v[-1, tcol]), int(ln[-1]))
        values.append(v)
        lines.append(ln)
    return np.concatenate(values), np.concatenate(lines), path


def read_kf_gins_nav(path, *, chunk_rows: int = 1 << 16) -> KfGinsNav:
    """Read a KF-GINS navigation result or a ``truth.nav`` reference (11 columns: GNSS week,
    seconds of week, lat, lon (deg), h (m), vN, vE, vD (m/s), roll, pitch, yaw (deg))."""
    v, lines, path = _read_output(path, "nav", chunk_rows)
    return KfGinsNav(
        week=v[:, 0].astype(np.int64),
        time=v[:, 1].copy(),
        lla=v[:, 2:5].copy(),
        velocity_ned=v[:, 5:8].copy(),
        rph=v[:, 8:11].copy(),
        lines=lines,
        path=path,
    )


def read_kf_gins_imu_error(path, *, chunk_rows: int = 1 << 16) -> KfGinsImuError:
    """Read a KF-GINS IMU error file (13 columns), converted to SI."""
    v, lines, path = _read_output(path, "imu_error", chunk_rows)
    return KfGinsImuError(
        time=v[:, 0].copy(),
        gyro_bias=units.to_si(v[:, 1:4], "deg/h"),
        accel_bias=units.to_si(v[:, 4:7], "mGal"),
        gyro_scale=units.to_si(v[:, 7:10], "ppm"),
        accel_scale=units.to_si(v[:, 10:13], "ppm"),
        lines=lines,
        path=path,
    )


def read_kf_gins_std(path, *, chunk_rows: int = 1 << 16) -> KfGinsStd:
    """Read a KF-GINS STD file (22 columns), converted to SI (attitude sd in degrees)."""
    v, lines, path = _read_output(path, "std", chunk_rows)
    return KfGinsStd(
        time=v[:, 0].copy(),
        position_sd=v[:, 1:4].copy(),
        velocity_sd=v[:, 4:7].copy(),
        rph_sd=v[:, 7:10].copy(),
        gyro_bias_sd=units.to_si(v[:, 10:13], "deg/h"),
        accel_bias_sd=units.to_si(v[:, 13:16], "mGal"),
        gyro_scale_sd=units.to_si(v[:, 16:19], "ppm"),
        accel_scale_sd=units.to_si(v[:, 19:22], "ppm"),
        lines=lines,
        path=path,
    )
