"""``dqnav fuse IMU_LOG --gnss GNSS``: GNSS/INS navigation of users' files with
:func:`dqnav.aided.run` (error-state Kalman filter, optional RTS smoother).

The IMU log is read whole (the filter is one compiled scan over the log), its sampling
checked uniform; the GNSS file by :func:`dqnav.io.read_gnss`. ``--config`` reads a KF-GINS
YAML configuration (:func:`dqnav.io.read_kf_gins_config`) and runs its job: its IMU file at
its ``imudatarate``, its GNSS file, initial state and 1σ, IMU noise, antenna lever arm and
start/end time; the command's flags override each. Outputs: a CSV (``--out-format csv``,
columns :data:`CSV_COLUMNS`, docs/data.md "dqnav fuse outputs") or KF-GINS' three files in a
folder (``--out-format kf-gins``), one row per filter epoch (every ``STEP`` ≈ 1 s).

Time: the state is reported at t0 + j·step on the IMU log's clock (GPS seconds of week for
KF-GINS); the filter starts at the end of the log's first row used (the row before is the
algorithm's past data), or at KF-GINS' ``starttime``.
"""

from __future__ import annotations

import contextlib
import math
import os

import numpy as np

from . import _common as c
from ._files import check_files

__all__ = [
    "add_parser",
    "run",
    "CSV_COLUMNS",
    "is_trajectory",
    "read_trajectory",
    "trajectory_errors",
    "print_trajectory_errors",
]

NAV_COLUMNS = ["time", "lat", "lon", "alt", "vn", "ve", "vd", "roll", "pitch", "heading"]
SD_COLUMNS = [
    "sd_north",
    "sd_east",
    "sd_down",
    "sd_vn",
    "sd_ve",
    "sd_vd",
    "sd_roll",
    "sd_pitch",
    "sd_heading",
]
BIAS_COLUMNS = [
    *(f"gyro_bias_{a}" for a in "xyz"),
    *(f"accel_bias_{a}" for a in "xyz"),
    *(f"gyro_bias_sd_{a}" for a in "xyz"),
    *(f"accel_bias_sd_{a}" for a in "xyz"),
]
CSV_COLUMNS = NAV_COLUMNS + SD_COLUMNS + BIAS_COLUMNS
ODOMETER_COLUMNS = ["odometer_scale", "odometer_scale_sd"]  # after CSV_COLUMNS, --odometer
UNIFORM = 1e-3  # largest relative deviation of an IMU interval from dt
STEP = 1.0  # s, the filter epoch (rounded to a multiple of dt)
ALIGN_SPEED = 2.0  # m/s: --align gnss takes the first epoch at least this fast
ALGORITHM = "lebedev:1,1,0,0,-1"  # history 1, k 1: one filter row per IMU row
IMU_MODEL_KEYS = {
    # key: (ImuModel field, datasheet unit)
    "arw": ("gyro_noise", "deg/sqrt(h)"),
    "vrw": ("accel_noise", "m/s/sqrt(h)"),
    "gbstd": ("gyro_bias_sd", "deg/h"),
    "abstd": ("accel_bias_sd", "mGal"),
    "gbtime": ("gyro_bias_time", "h"),
    "abtime": ("accel_bias_time", "h"),
    "corrtime": (None, "h"),
    "gsstd": ("gyro_scale_sd", "ppm"),
    "asstd": ("accel_scale_sd", "ppm"),
}

ZUPT_METHODS = ("glrt", "mv", "mag")  # dqnav.aided.detect_zero_velocity's detectors
NHC_EVERY = 0.1  # s: NHC samples, and at most one ZUPT/odometer sample, per sub-interval
ZUPT_KEYS = {
    # key: (default, kind, unit / meaning)
    "method": ("glrt", "method", "glrt, mv or mag"),
    "window": (3, "int", "samples"),
    "threshold": (5000.0, "float", "dimensionless"),
    "accel_sd": (0.01, "float", "m/s^2 per sample"),
    "gyro_sd": (0.1, "float", "deg/s per sample"),
    "sd": (0.01, "float", "m/s, the update's 1-sigma"),
    "zaru": (None, "float", "deg/s, the zero angular-rate update's 1-sigma"),
}


def _non_negative_float(text: str) -> float:
    import argparse

    x = c.finite_float(text)
    if x < 0:
        raise argparse.ArgumentTypeError(f"{text!r} is negative")
    return x


def add_parser(sub):
    p = sub.add_parser(
        "fuse",
        help="GNSS/INS navigation of an IMU log and a GNSS file (Kalman filter, smoother)",
        description="Navigate an IMU log aided by GNSS positions (and velocities where the "
        "file has them) with dqnav's error-state Kalman filter (dqnav.aided.run) and, with "
        "--smooth, its RTS smoother. --config KF-GINS.yaml runs KF-GINS' own job (IMU file, "
        "GNSS file, initial state, noise, lever arm, start/end time); flags override it. "
        "Results at every filter epoch (~1 s): --out-format csv (time,lat,lon,alt,vn,ve,vd,"
        "roll,pitch,heading, their 1-sigma, the bias estimates; docs/data.md) or kf-gins "
        "(a folder receiving KF_GINS_Navresult.nav, KF_GINS_IMU_ERR.txt, KF_GINS_STD.txt).",
    )
    p.add_argument("log", metavar="IMU_LOG", nargs="?", help="IMU log (default: the config's)")
    p.add_argument("--gnss", metavar="GNSS_FILE", help="GNSS solutions (default: the config's)")
    p.add_argument(
        "--gnss-format",
        choices=c.io_choices("GNSS_FORMATS"),
        help="GNSS file format (default: from the extension and first line)",
    )
    p.add_argument(
        "--gnss-sd",
        metavar="SD|N,E,D",
        help="1-sigma of the GNSS positions, m (one, or north, east, down) for files without "
        "sd columns (pyins' tables, a CSV without sd_n, sd_e, sd_d); a file's own sd wins",
    )
    p.add_argument(
        "--gnss-velocity-sd",
        metavar="SD|N,E,D",
        help="1-sigma of the GNSS velocities, m/s, for files with velocities but no sd of them",
    )
    c.add_log_options(p, positional=False)
    p.add_argument("--config", metavar="YAML", help="a KF-GINS configuration file")
    init = p.add_mutually_exclusive_group()
    init.add_argument(
        "--initial",
        metavar="LAT,LON,ALT,VN,VE,VD,ROLL,PITCH,HEADING",
        help="the state at the start (deg, deg, m, m/s x3, deg x3)",
    )
    init.add_argument(
        "--align",
        choices=["static", "gnss"],
        help="static: levelling and gyrocompassing over the first --align-time s at rest; "
        f"gnss: position, velocity and heading from the first GNSS epoch >= {ALIGN_SPEED} m/s",
    )
    p.add_argument(
        "--align-time",
        type=c.positive_float,
        default=60.0,
        metavar="S",
        help="seconds at rest for --align static (default 60)",
    )
    p.add_argument(
        "--imu-model",
        metavar="arw=..,vrw=..,gbstd=..,abstd=..,gbtime=..",
        help="IMU noise in datasheet units: arw deg/sqrt(h), vrw m/s/sqrt(h), gbstd deg/h, "
        "abstd mGal, gbtime/abtime/corrtime h (Gauss-Markov), gsstd/asstd ppm",
    )
    p.add_argument("--lever-arm", metavar="X,Y,Z", help="IMU -> antenna, body FRD, m")
    p.add_argument(
        "--mount-rph",
        metavar="R,P,Y",
        help="the IMU's mounting angles in the vehicle (deg): increments are rotated into the "
        "vehicle frame, whose attitude is reported",
    )
    p.add_argument("--fix-only", action="store_true", help="use RTKLIB Q = 1 (fix) epochs only")
    p.add_argument(
        "--zupt",
        nargs="?",
        const="",
        metavar="KEY=VALUE,...",
        help="zero-velocity updates at the samples dqnav.aided.detect_zero_velocity finds at "
        "rest in the log's rates, one per covariance sub-interval (0.1 s). Options (defaults): "
        "method=glrt|mv|mag (glrt), window=N samples (3), threshold=X (5000), "
        "accel_sd=m/s^2 (0.01) and gyro_sd=deg/s (0.1) per sample, sd=m/s of the update "
        "(0.01), zaru=deg/s: also zero angular-rate updates of that 1-sigma (off)",
    )
    p.add_argument(
        "--nhc",
        action="store_true",
        help=f"non-holonomic constraint (no lateral or vertical body velocity at --wheel-lever) "
        f"every {NHC_EVERY:g} s (one per covariance sub-interval)",
    )
    p.add_argument(
        "--nhc-sd",
        metavar="SD_Y,SD_Z",
        default="0.1,0.1",
        help="1-sigma of the NHC's lateral and vertical velocity, m/s (default 0.1,0.1)",
    )
    p.add_argument(
        "--odometer",
        metavar="FILE",
        help="odometer speeds: a table with a header naming columns time (s, the IMU log's "
        "clock) and speed (m/s, forward); one sample per covariance sub-interval used",
    )
    p.add_argument(
        "--odometer-sd",
        type=c.positive_float,
        default=0.05,
        metavar="M/S",
        help="1-sigma of an odometer speed (default 0.05 m/s)",
    )
    p.add_argument(
        "--odometer-scale-sd",
        type=_non_negative_float,
        default=0.01,
        metavar="K",
        help="1-sigma of the odometer's scale-factor error, estimated as a state (default "
        "0.01, i.e. 1%%; 0: the odometer is taken as exact in scale)",
    )
    p.add_argument(
        "--wheel-lever",
        metavar="X,Y,Z",
        help="IMU -> the point NHC and the odometer constrain (rear axle's centre), IMU axes "
        "as --lever-arm, m (default: the IMU itself)",
    )
    p.add_argument("--smooth", action="store_true", help="report the RTS smoother's estimates")
    p.add_argument(
        "--outage",
        metavar="START:LENGTH[:EVERY]",
        help="drop the GNSS epochs of simulated outages (s after the first epoch)",
    )
    p.add_argument(
        "--reference",
        metavar="REF",
        help="reference trajectory (KF-GINS truth.nav, or CSV time,lat,lon,alt[,vn,ve,vd]"
        "[,roll,pitch,heading]): errors and each outage's drift in the summary",
    )
    p.add_argument("--out-format", choices=["csv", "kf-gins"], default="csv")
    c.add_common(p)
    p.set_defaults(run=run)


# ------------------------------------------------------------------------------ options
def _numbers(text, option, n, names):
    parts = text.split(",")
    if len(parts) != n:
        raise c.CliError(f"{option} {text!r}: expected {n} comma-separated numbers {names}")
    try:
        v = [float(x) for x in parts]
    except ValueError:
        raise c.CliError(f"{option} {text!r}: not all fields are numbers") from None
    if not all(math.isfinite(x) for x in v):
        raise c.CliError(f"{option} {text!r}: every field must be finite")
    return np.array(v)


def _sds(text, option):
    """None, or a 1σ (3,) of ``SD`` or ``N,E,D`` (positive numbers)."""
    if text is None:
        return None
    n = len(text.split(","))
    v = _numbers(text, option, 3 if n == 3 else 1, "SD or N,E,D")
    if np.any(v <= 0):
        raise c.CliError(f"{option} {text!r}: a 1-sigma must be positive")
    return np.broadcast_to(v, (3,)).copy()


def parse_initial(text):
    v = _numbers(text, "--initial", 9, "LAT,LON,ALT,VN,VE,VD,ROLL,PITCH,HEADING")
    if not -90 <= v[0] <= 90:
        raise c.CliError(f"--initial: latitude {v[0]} is outside [-90, 90] degrees")
    return v


def parse_outage(text):
    """(start, length, every or None) of ``START:LENGTH[:EVERY]``."""
    parts = text.split(":")
    if len(parts) not in (2, 3):
        raise c.CliError(f"--outage {text!r}: expected START:LENGTH or START:LENGTH:EVERY (s)")
    try:
        v = [float(x) for x in parts]
    except ValueError:
        raise c.CliError(f"--outage {text!r}: not all fields are numbers") from None
    if not all(math.isfinite(x) for x in v) or v[0] < 0 or v[1] <= 0:
        raise c.CliError(f"--outage {text!r}: START must be >= 0 and LENGTH > 0 (finite s)")
    if len(v) == 3 and v[2] <= v[1]:
        raise c.CliError(f"--outage {text!r}: EVERY must be longer than LENGTH")
    return v[0], v[1], (v[2] if len(v) == 3 else None)


def outage_windows(spec, first, last):
    """The [start, end) windows (s, absolute) of an outage spec over epochs first..last."""
    start, length, every = spec
    out = []
    t = first + start
    while t <= last:
        out.append((t, t + length))
        if every is None:
            break
        t += every
    return out


def parse_imu_model(text, base=None):
    """{ImuModel field: SI value} from ``key=value,...`` in datasheet units (over ``base``)."""
    from dqnav import units

    fields = dict(base or {})
    corr = None
    for item in text.split(","):
        if not item.strip():
            continue
        key, eq, value = item.partition("=")
        key = key.strip()
        if not eq or key not in IMU_MODEL_KEYS:
            raise c.CliError(
                f"--imu-model: {item!r} is not KEY=VALUE with KEY one of "
                f"{', '.join(IMU_MODEL_KEYS)}"
            )
        try:
            x = float(value)
        except ValueError:
            raise c.CliError(f"--imu-model: {key}={value!r} is not a number") from None
        if not math.isfinite(x) or x < 0 or (key.endswith("time") and x == 0):
            raise c.CliError(f"--imu-model: {key}={value!r} must be finite and non-negative")
        field, unit = IMU_MODEL_KEYS[key]
        si = float(units.to_si(x, unit))
        if field is None:
            corr = si
        elif field.endswith("scale_sd"):
            fields[field] = np.full(3, si)
        else:
            fields[field] = si
    if corr is not None:
        fields.setdefault("gyro_bias_time", corr)
        fields.setdefault("accel_bias_time", corr)
    missing = [
        k
        for k, f in (("arw", "gyro_noise"), ("vrw", "accel_noise"))
        + (("gbstd", "gyro_bias_sd"), ("abstd", "accel_bias_sd"))
        if f not in fields
    ]
    if missing:
        raise c.CliError(f"--imu-model: {', '.join(missing)} missing (no --config gives them)")
    return fields


def parse_zupt(text):
    """The --zupt options {key: value} (:data:`ZUPT_KEYS`' defaults filled in; degrees as
    given: the caller converts gyro_sd and zaru to rad/s)."""
    out = {k: v[0] for k, v in ZUPT_KEYS.items()}
    for item in (text or "").split(","):
        if not item.strip():
            continue
        key, eq, value = item.partition("=")
        key, value = key.strip(), value.strip()
        if not eq or key not in ZUPT_KEYS:
            raise c.CliError(
                f"--zupt: {item!r} is not KEY=VALUE with KEY one of {', '.join(ZUPT_KEYS)}"
            )
        kind = ZUPT_KEYS[key][1]
        if kind == "method":
            if value not in ZUPT_METHODS:
                raise c.CliError(
                    f"--zupt: method={value!r}: the detector is one of {', '.join(ZUPT_METHODS)}"
                )
            out[key] = value
            continue
        try:
            x = int(value) if kind == "int" else float(value)
        except ValueError:
            what = "an integer" if kind == "int" else "a number"
            raise c.CliError(f"--zupt: {key}={value!r} is not {what}") from None
        if not math.isfinite(x) or x <= 0:
            raise c.CliError(f"--zupt: {key}={value!r} must be positive and finite")
        out[key] = x
    return out


def _config_imu(cfg):
    """ImuModel fields of a KF-GINS configuration (its Gauss-Markov model)."""
    fields = dict(
        gyro_noise=cfg.gyro_noise,
        accel_noise=cfg.accel_noise,
        gyro_bias_sd=cfg.gyro_bias_sd,
        accel_bias_sd=cfg.accel_bias_sd,
        gyro_bias_time=cfg.correlation_time,
        accel_bias_time=cfg.correlation_time,
    )
    if np.any(cfg.gyro_scale_sd > 0):
        fields["gyro_scale_sd"] = cfg.gyro_scale_sd
    if np.any(cfg.accel_scale_sd > 0):
        fields["accel_scale_sd"] = cfg.accel_scale_sd
    return fields


def _rotation(rph):
    """C (3, 3) of z-y-x angles (deg): x_outer = C x_inner."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_euler("ZYX", np.asarray(rph)[::-1], degrees=True).as_matrix()


# ------------------------------------------------------------------------------ inputs
class Job:
    """What one fuse run reads, resolved from the flags and the config."""

    def __init__(self, args):
        from dqnav import io

        self.cfg = io.read_kf_gins_config(args.config) if args.config else None
        cfg = self.cfg
        self.log = args.log or (cfg.resolve("imupath") if cfg else None)
        if self.log is None:
            raise c.CliError("no IMU_LOG: give one, or --config with its imupath")
        self.gnss = args.gnss or (cfg.resolve("gnsspath") if cfg else None)
        if self.gnss is None:
            raise c.CliError("no --gnss file: give one, or --config with its gnsspath")
        self.log_format = args.format or ("kf-gins" if cfg and not args.log else None)
        self.gnss_format = args.gnss_format or ("kf-gins" if cfg and not args.gnss else None)
        self.gnss_sd = _sds(args.gnss_sd, "--gnss-sd")
        self.gnss_velocity_sd = _sds(args.gnss_velocity_sd, "--gnss-velocity-sd")
        self.out = args.out
        if args.out_format == "kf-gins" and not self.out:
            if not cfg:
                raise c.CliError("--out-format kf-gins needs --out FOLDER (or a --config)")
            self.out = cfg.resolve("outputpath")
        if args.imu_model:
            self.imu = parse_imu_model(args.imu_model, _config_imu(cfg) if cfg else None)
        elif cfg:
            self.imu = _config_imu(cfg)
        else:
            raise c.CliError(
                "no IMU noise model: give --imu-model arw=..,vrw=..,gbstd=..,"
                "abstd=.. (or a --config)"
            )
        lever = cfg.antenna_lever if cfg else None
        if args.lever_arm:
            lever = _numbers(args.lever_arm, "--lever-arm", 3, "X,Y,Z")
        self.lever = lever
        self.mount = self.mount_rph = None
        if args.mount_rph:
            # C_vi (x_vehicle = C_vi x_imu), as aided.run(..., mounting_rph=) rotates by
            self.mount_rph = _numbers(args.mount_rph, "--mount-rph", 3, "R,P,Y")
            self.mount = _rotation(self.mount_rph)
        self.outage = parse_outage(args.outage) if args.outage else None
        if not (args.initial or args.align or cfg):
            raise c.CliError("no initial state: give --initial, --align static|gnss or --config")
        self.zupt = parse_zupt(args.zupt) if args.zupt is not None else None
        self.nhc_sd = _numbers(args.nhc_sd, "--nhc-sd", 2, "SD_Y,SD_Z") if args.nhc else None
        if self.nhc_sd is not None and np.any(self.nhc_sd <= 0):
            raise c.CliError(f"--nhc-sd {args.nhc_sd!r}: both 1-sigmas must be positive (m/s)")
        self.wheel_lever = None
        if args.wheel_lever:
            if not (args.nhc or args.odometer):
                raise c.CliError("--wheel-lever is used by --nhc and --odometer: give one")
            self.wheel_lever = _numbers(args.wheel_lever, "--wheel-lever", 3, "X,Y,Z")
        self.outputs = self._outputs(args)

    def _outputs(self, args):
        if not self.out:
            return c.outputs(args, (".csv",))
        if args.out_format == "csv":
            return c.outputs(args, (".csv",))
        from dqnav import io

        if not os.path.isdir(self.out):
            raise c.CliError(
                f"--out {self.out!r}: with --out-format kf-gins, --out is an existing folder"
            )
        outs = {"--plot": (args.plot, (".png",))}
        for name in io.KF_GINS_OUTPUTS.values():
            ext = os.path.splitext(name)[1]
            outs[f"--out {name}"] = (os.path.join(self.out, name), (ext,))
        return outs


def _uniform_dt(log, rate):
    """dt of the log (``1/rate`` when given), every interval checked against it."""
    from dqnav.io import LogError

    t = log.time
    if len(t) < 3:
        raise c.CliError(f"{log.path}: {len(t)} IMU row(s): too short to navigate")
    d = np.diff(t)
    dt = 1.0 / rate if rate else float(np.median(d))
    off = np.abs(d - dt) > UNIFORM * dt
    if off.any():
        i = int(np.argmax(off))
        raise LogError(
            log.path,
            int(log.lines[i + 1]),
            f"interval {d[i]:.6g} s differs from dt = {dt:.6g} s"
            + (f" (imudatarate {rate:g} Hz)" if rate else " (the median interval)")
            + f" by more than {UNIFORM:g}: fuse needs uniform sampling",
            unit=log.unit,
        )
    return dt


def _check_clocks(imu_t, gnss, log_path):
    a, b = float(imu_t[0]), float(imu_t[-1])
    inside = (gnss.time >= a) & (gnss.time <= b)
    if not inside.any():
        raise c.CliError(
            f"inconsistent clocks: the IMU log {log_path} spans [{a:.3f}, {b:.3f}] s and the "
            f"GNSS file {gnss.path} [{gnss.time[0]:.3f}, {gnss.time[-1]:.3f}] s: no GNSS epoch "
            "falls within the log (both must be on one clock, e.g. GPS seconds of week)"
        )
    return inside


def _start_index(time, t_start):
    """The row whose end is the start time (the filter's t0), the row before it past data."""
    i = int(np.searchsorted(time, t_start - 1e-9))
    return max(i, 0)


# ------------------------------------------------------------------------------ run
def run(args) -> int:
    import jax.numpy as jnp

    from dqnav import aided, io, nav

    job = Job(args)
    check_files(
        {
            "IMU_LOG": _log_files(job, args),
            "--gnss": job.gnss,
            "--config": args.config,
            "--reference": args.reference,
            "--odometer": args.odometer,
        },
        job.outputs,
    )
    dtype = jnp.float32 if args.float32 else jnp.float64
    cfg = job.cfg
    log = io.read_log(
        job.log,
        job.log_format,
        rule=args.rule,
        checks=c.checks(args),
        kind=args.kind,
        columns=c.parse_columns(args.columns),
        gyro_units=args.gyro_units,
        accel_units=args.accel_units,
    )
    try:
        gnss = io.read_gnss(
            job.gnss,
            job.gnss_format,
            position_sd=job.gnss_sd,
            velocity_sd=job.gnss_velocity_sd,
        )
    except ValueError as e:
        if isinstance(e, io.LogError):
            raise
        msg = str(e).replace("pass position_sd= (m, north east down)", "give --gnss-sd SD|N,E,D")
        raise c.CliError(msg) from None
    dt = _uniform_dt(log, cfg.imudatarate if cfg and not args.log else None)
    time = log.time
    # In the IMU's axes: aided.run(mounting_rph=) rotates them into the vehicle's.
    dth, dv = np.asarray(log.gyro, np.float64), np.asarray(log.accel, np.float64)
    lever = _to_vehicle(job, job.lever)

    if args.fix_only:
        if gnss.quality is None:
            raise c.CliError(f"--fix-only: {job.gnss} has no solution quality column (Q)")
        gnss = gnss.select(gnss.quality == 1)
        if not len(gnss):
            raise c.CliError(f"--fix-only: {job.gnss} has no fixed (Q = 1) epoch")
    inside = _check_clocks(time, gnss, job.log)
    if not inside.all():
        c.note(args, f"{int((~inside).sum())} GNSS epochs outside the IMU log's span ignored")
        gnss = gnss.select(inside)

    # The start: the state x0 at t0 = the end of row i0 (row i0 is the past data).
    x0_values, sd0, t_start = _initial(args, job, log, gnss, dt, lever)
    i0 = _start_index(time, t_start)
    i1 = len(time)
    if cfg is not None and cfg.endtime is not None and not args.log:
        i1 = int(np.searchsorted(time, cfg.endtime + 1e-9))
    if i1 - i0 < 3:
        raise c.CliError(
            f"{job.log}: fewer than 3 IMU rows between the start ({t_start:.3f} s) and the end"
        )
    t0 = float(time[i0])
    s = max(1, round(STEP / dt))
    step = s * dt
    n_rows = i1 - i0
    E = (n_rows - 1) // s
    if E < 1:
        raise c.CliError(f"{job.log}: {n_rows} IMU rows after the start: less than one {step} s")
    rows = slice(i0, i0 + 1 + E * s)
    gyro_bias0 = cfg.initial_gyro_bias if cfg else np.zeros(3)
    accel_bias0 = cfg.initial_accel_bias if cfg else np.zeros(3)
    dth_r = dth[rows] - gyro_bias0 * dt
    dv_r = dv[rows] - accel_bias0 * dt
    t_end = t0 + E * step
    keep = (gnss.time >= t0) & (gnss.time <= t_end)
    gnss = gnss.select(keep)
    windows = []
    if job.outage is not None and len(gnss):
        windows = outage_windows(job.outage, float(gnss.time[0]), float(gnss.time[-1]))
        out = np.zeros(len(gnss), bool)
        for a, b in windows:
            out |= (gnss.time >= a) & (gnss.time < b)
        gnss = gnss.select(~out)
    if not len(gnss):
        raise c.CliError(f"{job.gnss}: no GNSS epoch left within [{t0:.3f}, {t_end:.3f}] s")

    earth = nav.Earth()
    x0 = c.initial_state(x0_values, earth, dtype)
    P0 = aided.InitialCovariance(
        jnp.asarray(sd0[0:3], dtype), jnp.asarray(sd0[3:6], dtype), jnp.asarray(sd0[6:9], dtype)
    )
    imu = aided.ImuModel(**{k: jnp.asarray(v, dtype) for k, v in job.imu.items()})
    lever_j = None if lever is None or not np.any(lever) else jnp.asarray(lever, dtype)
    meas = [aided.Position(gnss.time, jnp.asarray(gnss.lla, dtype), gnss.position_sd, lever_j)]
    if gnss.velocity_ned is not None:
        vsd = gnss.velocity_sd if gnss.velocity_sd is not None else 0.1
        meas.append(
            aided.NedVelocity(gnss.time, jnp.asarray(gnss.velocity_ned, dtype), vsd, lever_j)
        )
    sub = _sub_interval(s, dt)
    aids, aid_lines = _aiding(args, job, time[rows], dth_r, dv_r, dt, sub, x0_values, earth, dtype)
    meas += aids
    alg = c.parse_algorithm(ALGORITHM)
    c.note(
        args,
        f"{E} filter epochs of {step:.6g} s, {len(gnss)} GNSS epochs; compiling and filtering",
    )
    result = aided.run(
        alg,
        jnp.asarray(dth_r, dtype),
        jnp.asarray(dv_r, dtype),
        dt,
        x0,
        P0,
        imu,
        meas,
        earth=earth,
        t0=t0,
        step=step,
        smooth=args.smooth,
        propagate_every=sub * dt,
        mounting_rph=None if job.mount_rph is None else job.mount_rph.tolist(),
    )
    est = result.smoothed if args.smooth else result
    table = _table(est, job, gyro_bias0, accel_bias0)
    if any(isinstance(m, aided.Odometer) and m.scale_state for m in aids):
        k = np.asarray(est.extra, np.float64)[:, :1]  # the only extra state: the scale
        ksd = np.asarray(est.extra_sd, np.float64)[:, :1]
        table = np.column_stack([table, k, ksd])
    bad = ~np.isfinite(table).all(axis=1)
    if bad.any():
        raise c.CliError(
            f"the filter diverged (non-finite state at t = {table[int(np.argmax(bad)), 0]!r} "
            "s): nothing written; check the initial state, the noise model and the units"
        )
    errors = None
    if args.reference:
        errors = trajectory_errors(table, read_trajectory(args.reference), earth, args.reference)
    if job.out:
        _write(args, job, table, gnss)
    if args.plot:
        _plot(args, table, gnss, windows, errors)
    _summary(args, job, table, result, gnss, windows, errors, aid_lines)
    return 0


def _to_vehicle(job, lever):
    """A lever arm given in the IMU's axes, in the vehicle's (aided.run's body) axes."""
    if lever is None or job.mount is None:
        return lever
    return job.mount @ np.asarray(lever, np.float64)


def _sub_interval(s: int, dt: float) -> int:
    """IMU steps per covariance sub-interval: the largest divisor of the epoch's s steps
    lasting at most NHC_EVERY (aided.run's own default rule), passed to it explicitly."""
    return max(c_ for c_ in range(1, s + 1) if s % c_ == 0 and c_ * dt <= NHC_EVERY * (1 + 1e-9))


def _one_per_cell(idx, sub: int):
    """Of sorted row indices ``idx`` (>= 1 after the start row), the last one in each
    covariance sub-interval (rows (q - 1)·sub + 1 … q·sub)."""
    idx = np.asarray(idx, np.int64)
    idx = idx[idx >= 1]
    if not idx.size:
        return idx
    cell = (idx - 1) // sub
    last = np.r_[cell[1:] != cell[:-1], True]
    return idx[last]


def _spans(t, gap):
    """[(first, last)] runs of the sorted times ``t`` with no step over ``gap``."""
    if not len(t):
        return []
    cut = np.flatnonzero(np.diff(t) > gap)
    starts = np.r_[0, cut + 1]
    ends = np.r_[cut, len(t) - 1]
    return [(float(t[a]), float(t[b])) for a, b in zip(starts, ends, strict=True)]


def _aiding(args, job, t_rows, dth, dv, dt, sub, x0_values, earth, dtype):
    """([measurement], [summary line]) of --zupt, --nhc and --odometer over the rows used
    (``t_rows`` (n,), row 0 the start row at t0, increments (n, 3) in the IMU's axes)."""
    import jax.numpy as jnp

    from dqnav import aided

    out, lines = [], []
    t0, t_end = float(t_rows[0]), float(t_rows[-1])
    wheel = _to_vehicle(job, job.wheel_lever)
    wheel = None if wheel is None else jnp.asarray(wheel, dtype)
    if job.zupt is not None:
        z = job.zupt
        g = float(earth.gravity(float(x0_values[0]), float(x0_values[2])))
        try:
            still = aided.detect_zero_velocity(
                None,  # the order only (checked uniform); seconds of week lose float32's bits
                dth / dt,
                dv / dt,
                method=z["method"],
                window=int(z["window"]),
                threshold=z["threshold"],
                accel_sd=z["accel_sd"],
                gyro_sd=np.radians(z["gyro_sd"]),
                g=g,
            )
        except ValueError as e:
            raise c.CliError(f"--zupt: {e}") from None
        idx = _one_per_cell(np.flatnonzero(np.asarray(still)), sub)
        tz = t_rows[idx]
        spans = _spans(tz, 1.5 * sub * dt)
        shown = ", ".join(f"[{a:.3f}, {b:.3f}]" for a, b in spans[:10])
        more = f" and {len(spans) - 10} more" if len(spans) > 10 else ""
        if not idx.size:
            c.note(args, "--zupt: the detector found no sample at rest (no update added)")
        zaru = z["zaru"] is not None
        line = (
            f"--zupt ({z['method']}, window {int(z['window'])}, threshold {z['threshold']:g}"
            + (f"; zero angular-rate updates too, 1-sigma {z['zaru']:g} deg/s" if zaru else "")
            + f"): {idx.size} zero-velocity updates (one per {sub * dt:g} s) in "
            f"{len(spans)} stationary span(s) {shown}{more} s"
        )
        if idx.size:
            out.append(aided.ZeroVelocity(tz, jnp.asarray(z["sd"], dtype)))
            if zaru:
                out.append(aided.ZeroAngularRate(tz, jnp.asarray(np.radians(z["zaru"]), dtype)))
        lines.append(line)
    if job.nhc_sd is not None:
        tn = t_rows[sub::sub]
        line = f"--nhc: {tn.size} non-holonomic updates (every {sub * dt:g} s)"
        out.append(aided.NonHolonomic(tn, jnp.asarray(job.nhc_sd, dtype), wheel))
        lines.append(line)
    if args.odometer:
        to, speed = read_odometer(args.odometer)
        inside = (to > t0) & (to <= t_end)
        if not inside.any():
            raise c.CliError(
                f"inconsistent clocks: the odometer file {args.odometer} spans [{to[0]:.3f}, "
                f"{to[-1]:.3f}] s and the filter [{t0:.3f}, {t_end:.3f}] s: no sample within "
                "(both must be on the IMU log's clock)"
            )
        to, speed = to[inside], speed[inside]
        cell = np.ceil((to - t0) / (sub * dt) - 1e-9).astype(np.int64)
        last = np.r_[cell[1:] != cell[:-1], True]
        if (~last).any():
            c.note(args, f"--odometer: {int((~last).sum())} samples dropped (one per sub-interval)")
        to, speed = to[last], speed[last]
        odo = aided.Odometer(
            to,
            jnp.asarray(speed, dtype),
            jnp.asarray(args.odometer_sd, dtype),
            scale_sd=jnp.asarray(args.odometer_scale_sd, dtype),
            lever_arm=wheel,
        )
        line = f"--odometer: {to.size} speeds used (1-sigma {args.odometer_sd:g} m/s)"
        out.append(odo)
        lines.append(line)
    return out, lines


def read_odometer(path):
    """(time (n,) s, speed (n,) m/s) of an odometer table: a header row naming ``time`` and
    ``speed`` (other columns ignored), comma, tab or space separated, ``#`` comments;
    malformed lines, non-finite values and non-increasing times refused with FILE:LINE."""
    from ._references import read_reference

    r = read_reference(path, ("time", "speed"))
    return r["time"], r["speed"]


def _log_files(job, args):
    from dqnav import io

    if os.path.isdir(job.log):
        return io.open_log(job.log, job.log_format).files
    return job.log


def _initial(args, job, log, gnss, dt, lever):
    """(state (9,), 1σ (9,) NED m, m/s, deg, start time) from the flags or the config."""
    cfg = job.cfg
    pos_sd = gnss.position_sd[0]
    if args.initial:
        v = parse_initial(args.initial)
        sd = (
            np.concatenate([cfg.initial_position_sd, cfg.initial_velocity_sd, cfg.initial_rph_sd])
            if cfg
            else np.concatenate([pos_sd, [0.1] * 3, [1.0, 1.0, 5.0]])
        )
        t = cfg.starttime if cfg and not args.log else float(log.time[0])
        return v, sd, t
    if args.align == "gnss":
        return _align_gnss(gnss, lever)
    if args.align == "static":
        return _align_static(args, job, log, gnss)
    v = np.concatenate([cfg.initial_lla, cfg.initial_velocity_ned, cfg.initial_rph])
    sd = np.concatenate([cfg.initial_position_sd, cfg.initial_velocity_sd, cfg.initial_rph_sd])
    if np.any(sd <= 0):
        raise c.CliError(
            f"{cfg.path}: initposstd, initvelstd and initattstd must be positive (a 1-sigma "
            "of 0 makes the filter's covariance singular)"
        )
    t = cfg.starttime if not args.log else float(log.time[0])
    return v, sd, t


def _align_gnss(gnss, lever=None):
    """The state at the first GNSS epoch at ALIGN_SPEED or faster: the antenna's position less
    the lever arm (rotated by the heading, level assumed), its velocity, the heading of it."""
    from dqnav import nav

    if gnss.velocity_ned is not None:
        v, t, lla, psd = gnss.velocity_ned, gnss.time, gnss.lla, gnss.position_sd
        vsd = gnss.velocity_sd if gnss.velocity_sd is not None else np.full_like(v, 0.1)
    else:  # velocities from differenced positions, at the mid-epochs' start
        if len(gnss) < 2:
            raise c.CliError("--align gnss: one GNSS epoch; velocity needs two")
        lat = np.radians(gnss.lla[:, 0])
        R = 6378137.0
        dn = np.diff(gnss.lla[:, 0]) * np.pi / 180 * R
        de = np.diff(gnss.lla[:, 1]) * np.pi / 180 * R * np.cos(lat[:-1])
        dd = -np.diff(gnss.lla[:, 2])
        dtg = np.diff(gnss.time)[:, None]
        v = np.column_stack([dn, de, dd]) / dtg
        t, lla, psd = gnss.time[:-1], gnss.lla[:-1], gnss.position_sd[:-1]
        vsd = np.sqrt(2) * gnss.position_sd[:-1] / dtg
    speed = np.hypot(v[:, 0], v[:, 1])
    ok = speed >= ALIGN_SPEED
    if not ok.any():
        raise c.CliError(
            f"--align gnss: no GNSS epoch at {ALIGN_SPEED} m/s or faster: the heading is unknown "
            "(use --align static or --initial)"
        )
    i = int(np.argmax(ok))
    heading = float(np.asarray(nav.heading_from_velocity(v[i])))
    hsd = float(np.degrees(np.hypot(vsd[i, 0], vsd[i, 1]) / speed[i])) + 2.0
    pos = np.array(lla[i], np.float64)
    if lever is not None:
        d = _rotation([0.0, 0.0, heading]) @ lever  # NED, m
        R = 6378137.0
        pos[0] -= np.degrees(d[0] / R)
        pos[1] -= np.degrees(d[1] / (R * np.cos(np.radians(pos[0]))))
        pos[2] += d[2]
    state = np.concatenate([pos, v[i], [0.0, 0.0, heading]])
    sd = np.concatenate([psd[i], vsd[i], [2.0, 2.0, hsd]])
    return state, sd, float(t[i])


def _align_static(args, job, log, gnss):
    from dqnav import nav

    dtv = np.diff(log.time)
    dts = np.concatenate([[dtv[0]], dtv]) if log.dt is None else log.dt
    rest = log.time <= log.time[0] + args.align_time
    if rest.sum() < 10:
        raise c.CliError(f"--align static: fewer than 10 IMU rows in the first {args.align_time} s")
    gyro = log.gyro[rest] / dts[rest, None]
    accel = log.accel[rest] / dts[rest, None]
    if job.mount is not None:  # the vehicle's attitude
        gyro, accel = gyro @ job.mount.T, accel @ job.mount.T
    t_end = float(log.time[rest][-1])
    lla = np.array([np.interp(t_end, gnss.time, gnss.lla[:, j]) for j in range(3)])
    try:
        rph, rph_sd = nav.align(log.time[rest], gyro, accel, lla[0], lla[2])
    except ValueError as e:
        raise c.CliError(f"--align static over the first {args.align_time} s: {e}") from None
    rph_sd = np.maximum(np.asarray(rph_sd), [0.05, 0.05, 0.5])
    state = np.concatenate([lla, [0.0, 0.0, 0.0], np.asarray(rph)])
    sd = np.concatenate([gnss.position_sd[0], [0.05] * 3, rph_sd])
    return state, sd, t_end


def _table(est, job, gyro_bias0, accel_bias0):
    """The CSV's rows (M, len(CSV_COLUMNS)) of the estimates, biases in the IMU's axes."""
    from dqnav import units

    cols = np.asarray(c.trajectory_columns(est.trajectory), np.float64)
    bg = np.asarray(est.gyro_bias, np.float64) + gyro_bias0
    ba = np.asarray(est.accel_bias, np.float64) + accel_bias0
    bgs, bas = np.asarray(est.gyro_bias_sd), np.asarray(est.accel_bias_sd)
    if job.mount is not None:  # vehicle axes → the IMU's
        R = job.mount.T
        bg, ba = (bg - gyro_bias0) @ R.T + gyro_bias0, (ba - accel_bias0) @ R.T + accel_bias0
        bgs = np.sqrt(bgs**2 @ (R**2).T)
        bas = np.sqrt(bas**2 @ (R**2).T)
    return np.column_stack(
        [
            np.asarray(est.time, np.float64),
            cols[:, :9],  # lat, lon, alt, v_NED, roll, pitch, heading
            np.asarray(est.position_sd),
            np.asarray(est.velocity_sd),
            np.asarray(est.rph_sd),
            units.from_si(bg, "deg/h"),
            units.from_si(ba, "mGal"),
            units.from_si(bgs, "deg/h"),
            units.from_si(bas, "mGal"),
        ]
    ).astype(np.float64)


def _comments(args, job):
    return [
        f"dqnav fuse of {job.log} with {job.gnss}"
        + (f" (config {args.config})" if args.config else "")
        + (", RTS smoother" if args.smooth else ", Kalman filter"),
        "time [s]: filter epochs on the IMU log's clock",
        "lat, lon [deg], alt [m] above the WGS-84 ellipsoid; vn, ve, vd [m/s] NED",
        "roll, pitch, heading [deg]: z-y-x; body x forward, y right, z down",
        "sd_*: 1-sigma [m NED, m/s NED, deg]",
        "gyro_bias_* [deg/h], accel_bias_* [mGal]: estimates and 1-sigma, IMU axes",
        *(
            ["odometer_scale: the odometer's scale-factor error k (measured = (1 + k) true)"]
            if args.odometer and args.odometer_scale_sd > 0
            else []
        ),
    ]


def _write(args, job, table, gnss):
    from dqnav import io

    if args.out_format == "csv":
        columns = CSV_COLUMNS + ODOMETER_COLUMNS[: table.shape[1] - len(CSV_COLUMNS)]
        with io.TableWriter(job.out, columns, _comments(args, job)) as w:
            w.write(table)
        return
    from dqnav import units

    m = len(table)
    zeros = np.zeros((m, 3))
    path = lambda kind: os.path.join(job.out, io.KF_GINS_OUTPUTS[kind])  # noqa: E731
    with contextlib.ExitStack() as stack:
        nav_w = stack.enter_context(io.KfGinsWriter(path("nav"), "nav", week=gnss.week or 0))
        err_w = stack.enter_context(io.KfGinsWriter(path("imu_error"), "imu_error"))
        std_w = stack.enter_context(io.KfGinsWriter(path("std"), "std"))
        nav_w.write(
            time=table[:, 0], lla=table[:, 1:4], velocity_ned=table[:, 4:7], rph=table[:, 7:10]
        )
        bg = units.to_si(table[:, 19:22], "deg/h")
        ba = units.to_si(table[:, 22:25], "mGal")
        err_w.write(
            time=table[:, 0], gyro_bias=bg, accel_bias=ba, gyro_scale=zeros, accel_scale=zeros
        )
        std_w.write(
            time=table[:, 0],
            position_sd=table[:, 10:13],
            velocity_sd=table[:, 13:16],
            rph_sd=table[:, 16:19],
            gyro_bias_sd=units.to_si(table[:, 25:28], "deg/h"),
            accel_bias_sd=units.to_si(table[:, 28:31], "mGal"),
            gyro_scale_sd=zeros,
            accel_scale_sd=zeros,
        )


# ------------------------------------------------------------------------------ references
def is_trajectory(path) -> bool:
    """Whether ``path`` is a navigation output: a KF-GINS folder or ``.nav`` file, or a CSV
    whose header names time, lat, lon and alt."""
    from dqnav import io

    if os.path.isdir(path):
        return os.path.isfile(os.path.join(path, io.KF_GINS_OUTPUTS["nav"]))
    if str(path).lower().endswith(".nav"):
        return True
    try:
        with open(path, encoding="utf-8", errors="replace") as f:
            for line in f:
                if line.strip() and not line.lstrip().startswith("#"):
                    names = {x.strip() for x in line.split(",")}
                    return {"time", "lat", "lon", "alt"} <= names
    except OSError:
        return False
    return False


def read_trajectory(path) -> dict:
    """A trajectory as {time, lat, lon, alt[, vn, ve, vd, roll, pitch, heading]: (n,)}: a
    KF-GINS navigation result or ``truth.nav`` (a ``.nav`` file, or a folder holding
    KF_GINS_Navresult.nav), else a CSV with a header (pyins' VN, VE, VD accepted)."""
    from dqnav import io

    from ._references import read_reference

    if os.path.isdir(path):
        path = os.path.join(path, io.KF_GINS_OUTPUTS["nav"])
    if str(path).lower().endswith(".nav"):
        r = io.read_kf_gins_nav(path)
        cols = np.column_stack([r.time, r.lla, r.velocity_ned, r.rph])
        return dict(zip(NAV_COLUMNS, cols.T, strict=True))
    return read_reference(
        path,
        ("time", "lat", "lon", "alt"),
        ("vn", "ve", "vd", "roll", "pitch", "heading"),
        {"VN": "vn", "VE": "ve", "VD": "vd"},
    )


def trajectory_errors(table, ref: dict, earth, ref_path="reference") -> dict:
    """Errors of the rows ``table`` (columns as :data:`NAV_COLUMNS`) at the reference times
    within them (linear interpolation; angles unwrapped; differences wrapped to ±180°);
    north and east in metres on the local radii of curvature, down = −Δalt."""
    t = table[:, 0]
    inside = (ref["time"] >= t[0]) & (ref["time"] <= t[-1])
    if not inside.any():
        raise c.CliError(f"{ref_path}: no reference time within [{t[0]}, {t[-1]}] s")
    tr = ref["time"][inside]
    at = lambda j: np.interp(tr, t, table[:, j])  # noqa: E731
    lat = np.radians(at(1))
    s = 1 - earth.e2 * np.sin(lat) ** 2
    rm = earth.a * (1 - earth.e2) / s**1.5
    rn = earth.a / np.sqrt(s)
    out = {"time": tr}
    out["north"] = np.radians(at(1) - ref["lat"][inside]) * (rm + at(3))
    dlon = (at(2) - ref["lon"][inside] + 180) % 360 - 180
    out["east"] = np.radians(dlon) * (rn + at(3)) * np.cos(lat)
    out["down"] = -(at(3) - ref["alt"][inside])
    for j, name in ((4, "vn"), (5, "ve"), (6, "vd")):
        if name in ref:
            out[name] = at(j) - ref[name][inside]
    for j, name in ((7, "roll"), (8, "pitch"), (9, "heading")):
        if name in ref:
            u = np.interp(tr, t, np.unwrap(table[:, j], period=360))
            out[name] = (u - ref[name][inside] + 180) % 360 - 180
    return out


UNITS = {"north": "m", "east": "m", "down": "m", "vn": "m/s", "ve": "m/s", "vd": "m/s"}


def print_trajectory_errors(errors):
    print(f"errors at {len(errors['time'])} reference times:")
    print("| quantity | RMS | max abs | final |")
    print("|---|---|---|---|")
    for k, e in errors.items():
        if k == "time":
            continue
        unit = UNITS.get(k, "deg")
        rms = float(np.sqrt(np.mean(e**2)))
        print(f"| {k} [{unit}] | {rms:.4g} | {np.max(np.abs(e)):.4g} | {e[-1]:.4g} |")


# ------------------------------------------------------------------------------ report
def _summary(args, job, table, result, gnss, windows, errors, aid_lines=()):
    last = table[-1]
    _, rej = result.rejected.get("position", (None, np.zeros(0, bool)))
    print(
        f"dqnav fuse: {len(table)} epochs [{table[0, 0]:.3f}, {last[0]:.3f}] s, "
        f"{len(gnss)} GNSS epochs used ({int(np.sum(np.asarray(rej)))} rejected)"
        + (", smoothed" if args.smooth else "")
    )
    print(
        f"final lat {last[1]:.9f} deg, lon {last[2]:.9f} deg, alt {last[3]:.4f} m "
        f"(1-sigma N/E/D {last[10]:.3f}/{last[11]:.3f}/{last[12]:.3f} m); v_NED "
        f"[{last[4]:.4f}, {last[5]:.4f}, {last[6]:.4f}] m/s; roll {last[7]:.4f}, pitch "
        f"{last[8]:.4f}, heading {last[9]:.4f} deg"
    )
    print(
        f"gyro bias [{last[19]:.3f}, {last[20]:.3f}, {last[21]:.3f}] deg/h, accel bias "
        f"[{last[22]:.2f}, {last[23]:.2f}, {last[24]:.2f}] mGal"
    )
    for line in aid_lines:
        print(line)
    if table.shape[1] > len(CSV_COLUMNS):
        print(f"odometer scale factor error {last[-2]:.6f} (1-sigma {last[-1]:.6f})")
    if errors is not None:
        print_trajectory_errors(errors)
    for a, b in windows:
        # the last epoch inside the outage (the next one has the first fix after it)
        j = min(max(int(np.searchsorted(table[:, 0], b - 1e-9)) - 1, 0), len(table) - 1)
        sd = float(np.hypot(table[j, 10], table[j, 11]))
        line = f"outage [{a:.3f}, {b:.3f}) s: horizontal 1-sigma {sd:.3f} m at its end"
        if errors is not None:
            te = errors["time"]
            k = int(np.argmin(np.abs(te - table[j, 0])))
            drift = float(np.hypot(errors["north"][k], errors["east"][k]))
            line += f", drift {drift:.3f} m against the reference at t = {te[k]:.3f} s"
        print(line)
    if job.out:
        print(f"wrote {job.out}")


def _plot(args, table, gnss, windows, errors):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    lat0, lon0 = np.radians(table[0, 1]), table[0, 2]
    R = 6378137.0
    north = lambda lat: np.radians(lat - table[0, 1]) * R  # noqa: E731
    east = lambda lon: np.radians(lon - lon0) * R * np.cos(lat0)  # noqa: E731
    fig, (ax_map, ax_err) = plt.subplots(2, 1, figsize=(8, 9))
    ax_map.plot(east(table[:, 2]), north(table[:, 1]), "-", lw=1, label="dqnav fuse")
    ax_map.plot(east(gnss.lla[:, 1]), north(gnss.lla[:, 0]), ".", ms=3, label="GNSS epochs")
    for i, (a, b) in enumerate(windows):
        w = (table[:, 0] >= a) & (table[:, 0] <= b)
        ax_map.plot(
            east(table[w, 2]), north(table[w, 1]), "r-", lw=2, label="outage" if i == 0 else None
        )
    ax_map.set_xlabel("east [m]")
    ax_map.set_ylabel("north [m]")
    ax_map.set_aspect("equal", adjustable="datalim")
    ax_map.legend(loc="best")
    ax_map.set_title("dqnav fuse: trajectory")
    t = table[:, 0] - table[0, 0]
    for j, name in ((10, "north"), (11, "east"), (12, "down")):
        (line,) = ax_err.plot(t, 3 * table[:, j], "--", lw=1, label=f"3σ {name}")
        ax_err.plot(t, -3 * table[:, j], "--", lw=1, color=line.get_color())
        if errors is not None:
            ax_err.plot(
                errors["time"] - table[0, 0],
                errors[name],
                "-",
                lw=1,
                color=line.get_color(),
                label=f"error {name}",
            )
    for a, b in windows:
        ax_err.axvspan(a - table[0, 0], b - table[0, 0], color="r", alpha=0.1)
    ax_err.set_xlabel("time [s]")
    ax_err.set_ylabel("position error and 3σ [m]" if errors is not None else "±3σ [m]")
    ax_err.legend(loc="best", fontsize="small", ncol=2)
    fig.tight_layout()
    c.save_plot(fig, args.plot)
    plt.close(fig)
