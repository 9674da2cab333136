"""``dqnav navigate LOG --initial …``: Earth-referenced navigation (dqnav.nav) of a log.

Streamed: the log is read chunk by chunk and navigated by :func:`dqnav.nav.navigate_chunks`
(the one-shot :func:`dqnav.nav.navigate`'s arithmetic, the state carried across chunks), so
memory is bounded by ``--chunk-steps`` and the reader's chunk whatever the log's length; the
output rows, the reference errors and the plot's points are produced as the pieces come.
The sampling must be uniform (one sub-interval dt: the median interval of the first chunk
read, every later interval checked against it). Output rows: the initial state at the start
of the first increment, then one row per computation step at its end time.
"""

from __future__ import annotations

import contextlib

import numpy as np

from . import _common as c
from ._files import check_files
from ._nav_report import Reference, plot, print_errors
from ._references import check_finite_rows

COLUMNS = [
    "time",
    "lat",
    "lon",
    "alt",
    "vn",
    "ve",
    "vd",
    "roll",
    "pitch",
    "heading",
    "qw",
    "qx",
    "qy",
    "qz",
]
UNIFORM = 1e-3  # largest relative deviation of an interval from dt


def add_parser(sub):
    p = sub.add_parser(
        "navigate",
        help="latitude, longitude, altitude, NED velocity and attitude of a log",
        description="Navigate an IMU log on the rotating Earth (WGS-84, NED, body x forward "
        "y right z down) from an initial state. Output columns time,lat,lon,alt,vn,ve,vd,"
        "roll,pitch,heading,qw,qx,qy,qz (degrees, m, m/s; q body -> NED, scalar first). "
        "With --reference, the error table against a reference trajectory and its plots. "
        "Streamed: read and navigated in chunks (--chunk-steps), memory bounded whatever the "
        "log's length; uniform sampling needed (dt: the median interval of the first rows).",
    )
    c.add_log_options(p)
    p.add_argument(
        "--initial",
        required=True,
        metavar="LAT,LON,ALT,VN,VE,VD,ROLL,PITCH,HEADING",
        help="initial state: degrees, degrees, m, m/s ×3, degrees ×3",
    )
    p.add_argument(
        "--gravity",
        choices=["wgs84", "somigliana"],
        default="wgs84",
        help="normal gravity model (default wgs84)",
    )
    p.add_argument(
        "--algorithm",
        default=c.DEFAULT_ALGORITHM,
        metavar="SPEC",
        help=f"the coning/sculling algorithm (default {c.DEFAULT_ALGORITHM})",
    )
    p.add_argument(
        "--reference",
        metavar="REF",
        help="reference trajectory CSV: time,lat,lon,alt[,vn,ve,vd][,roll,pitch,"
        "heading] (pyins' VN,VE,VD accepted)",
    )
    c.add_common(p)
    p.set_defaults(run=run)


def parse_initial(text):
    parts = text.split(",")
    if len(parts) != 9:
        raise c.CliError(
            f"--initial {text!r}: expected 9 comma-separated numbers LAT,LON,ALT,"
            f"VN,VE,VD,ROLL,PITCH,HEADING, got {len(parts)}"
        )
    try:
        v = [float(x) for x in parts]
    except ValueError:
        raise c.CliError(f"--initial {text!r}: not all fields are numbers") from None
    if not all(np.isfinite(v)):
        raise c.CliError(f"--initial {text!r}: every field must be finite")
    if not -90 <= v[0] <= 90:
        raise c.CliError(f"--initial: latitude {v[0]} is outside [-90, 90] degrees")
    return v


class _Uniform:
    """Checks that every interval of the log equals one dt (its first chunk's median)."""

    def __init__(self):
        self.dt = None
        self.last_time = None  # the previous chunk's last row time

    def __call__(self, log):
        from dqnav.io import LogError

        if log.dt is not None:
            intervals, rows = log.dt, log.lines
        elif self.last_time is None:
            intervals, rows = np.diff(log.time), log.lines[1:]
        else:
            intervals, rows = np.diff(log.time, prepend=self.last_time), log.lines
        if len(log):
            self.last_time = float(log.time[-1])
        if self.dt is None:
            if not len(intervals):
                return
            self.dt = float(np.median(intervals))
        off = np.abs(intervals - self.dt) > UNIFORM * self.dt
        if off.any():
            i = int(np.argmax(off))
            raise LogError(
                log.path,
                int(rows[i]),
                f"interval {intervals[i]:.6g} s differs from dt = {self.dt:.6g} s (the median "
                f"of the first rows) by more than {UNIFORM:g}: navigate needs uniform sampling "
                "(resample the log, or use `dqnav attitude`)",
                unit=log.unit,
            )


def _increments(args, reader, dtype, uniform, times):
    """The log's checked increment chunks, their rows' end times appended to ``times``."""
    import jax.numpy as jnp

    from dqnav import io

    chunks = io.increment_chunks(reader, rule=args.rule, checks=c.checks(args))
    held = []  # the first rows, until dt and the start time are known
    for log in chunks:
        uniform(log)
        if not times.started:
            held.append(log)
            joined = io.concatenate(held) if len(held) > 1 else log
            need = max(times.hist, 1 if joined.dt is not None else 2)
            if uniform.dt is None or len(joined) < need:
                continue
            times.start(joined)
            log, held = joined, []
        times.add(log.time, log.lines)
        yield jnp.asarray(log.gyro, dtype), jnp.asarray(log.accel, dtype)
    if held:  # too short to know dt or the start time
        n = sum(len(x) for x in held)
        raise c.CliError(
            f"{args.log}: {n} increment row(s): the algorithm needs history + k = "
            f"{times.hist + times.k} (and two rows for the interval when the log has no dt)"
        )


class _Times:
    """The log time of each output row (step ends), kept only until its row is out."""

    def __init__(self, k, hist):
        self.k, self.hist, self.started = k, hist, False
        self.rows = np.zeros(0)  # row times from global row `offset` on
        self.lines = np.zeros(0, np.int64)  # and their lines in the log (when added)
        self.taken_lines = None  # the log lines of the rows of the last take()
        self.offset = 0
        self.next_step = 0  # the next output row's step

    def start(self, first):
        from dqnav import io

        self.started = True
        self.t0 = float(first.time[self.hist - 1]) if self.hist else io.start_time(first)

    def add(self, t, lines=None):
        self.rows = np.concatenate([self.rows, t])
        if lines is not None:
            self.lines = np.concatenate([self.lines, lines])

    def take(self, n):
        """Times of the next n output rows (step 0: the initial state's time)."""
        steps = self.next_step + np.arange(n)
        ends = self.hist + self.k * steps - 1 - self.offset
        out = np.where(steps == 0, self.t0, self.rows[np.maximum(ends, 0)])
        track = len(self.lines) == len(self.rows)
        if track:
            self.taken_lines = np.where(steps == 0, 0, self.lines[np.maximum(ends, 0)])
        self.next_step += n
        drop = max(0, self.hist + self.k * self.next_step - 1 - self.offset)
        self.rows, self.offset = self.rows[drop:], self.offset + drop
        if track:
            self.lines = self.lines[drop:]
        return out


def run(args) -> int:
    import jax.numpy as jnp

    from dqnav import TooFewIncrements, io, nav

    from ._attitude import PLOT_POINTS, Decimated

    init = parse_initial(args.initial)
    alg = c.parse_algorithm(args.algorithm)
    k, hist = alg.k, alg.history
    reader = c.open_reader(args)
    check_files({"LOG": reader.files, "--reference": args.reference}, c.outputs(args))
    dtype = jnp.float32 if args.float32 else jnp.float64
    earth = nav.Earth(gravity=args.gravity)
    x0 = c.initial_state(init, earth, dtype)
    ref = Reference(args.reference, earth) if args.reference else None
    uniform, times, stats = _Uniform(), _Times(k, hist), {}
    chunks = _increments(args, reader, dtype, uniform, times)
    first = next(chunks, None)  # dt is known once the first chunk is read
    if first is None:
        raise c.CliError(
            f"{args.log}: no increment rows, the algorithm needs history + k = {hist + k}"
        )
    dt = uniform.dt
    pieces = nav.navigate_chunks(
        alg,
        _chained(first, chunks),
        dt,
        x0,
        earth=earth,
        chunk_steps=args.chunk_steps,
        stats=stats,
    )
    points = Decimated(PLOT_POINTS)
    writer = io.TableWriter(args.out, COLUMNS, comments(args, alg, earth, dt)) if args.out else None
    bar = c.progress_bar(
        args,
        reader.size,
        "B" if reader.format in ("kf-gins", "csv", "pyins", "gnss-ins-sim") else "rows",
    )
    last, done = None, 0
    try:
        with bar, writer or contextlib.nullcontext() as w:
            for piece in pieces:
                table = _rows(piece, times.take(len(piece.time)))
                check_finite_rows(table, COLUMNS, times.taken_lines, reader, not args.no_unit_check)
                if w is not None:
                    w.write(table)
                if args.plot:
                    points.add(table)
                if ref is not None:
                    ref.add(table)
                last = table[-1]
                pos = reader.position
                bar.update(pos - done)
                done = pos
    except TooFewIncrements as e:  # a log too short for one step: name the log
        raise c.CliError(f"{args.log}: {e}") from None
    errors = None
    if ref is not None:
        errors = ref.errors()
        print_errors(errors)
    if args.plot:
        plot(points.rows(last), errors, args.plot, args.log)
    if stats.get("dropped_rows"):
        c.note(
            args,
            f"{stats['dropped_rows']} increment rows after the last full step (k = {k}) "
            "were not used",
        )
    print(f"{stats['steps']} steps of {k * dt:.6g} s, t = {last[0]:.6g} s at the end")
    print(
        f"final lat {last[1]:.9f} deg, lon {last[2]:.9f} deg, alt {last[3]:.4f} m; "
        f"v_NED [{last[4]:.4f}, {last[5]:.4f}, {last[6]:.4f}] m/s; roll {last[7]:.4f}, "
        f"pitch {last[8]:.4f}, heading {last[9]:.4f} deg"
    )
    if args.out:
        print(f"wrote {args.out}")
    return 0


def _chained(first, rest):
    yield first
    yield from rest


def _rows(piece, time):
    """The output rows of a piece: its time column and the columns of one compiled program.

    The program is traced for one length only, the first piece's (tracing the geodetic and
    attitude views costs 0.04 s a length, and the first, middle and last pieces differ):
    every piece is cut into slices of that many states, the last slice padded with copies of
    its last state (each row's columns depend on that row alone)."""
    from dqnav import nav

    if not _COLUMN_ROWS:
        _COLUMN_ROWS.append(len(piece.time))
    size = _COLUMN_ROWS[0]
    arrays = [np.asarray(x) for x in (piece.ecef, piece.velocity_ecef, piece.quaternion_eb)]
    n = len(time)
    out = []
    for a in range(0, n, size):
        part = [x[a : a + size] for x in arrays]
        m = len(part[0])
        if m < size:
            part = [np.pad(x, ((0, size - m), (0, 0)), mode="edge") for x in part]
        tr = nav.NavTrajectory(np.zeros(size, arrays[0].dtype), *part, piece.earth)
        out.append(np.asarray(c.trajectory_columns(tr), np.float64)[:m])
    if not out:  # a piece without states: no rows
        return np.zeros((0, len(COLUMNS)))
    return np.column_stack([time, np.concatenate(out)])


_COLUMN_ROWS = []  # the state count c.trajectory_columns is traced for (the first piece's)


def comments(args, alg, earth, dt):
    return [
        f"dqnav navigate of {args.log} (rates -> increments by the {args.rule} rule where the "
        f"log holds rates), algorithm {args.algorithm} (k = {alg.k}, history = {alg.history}), "
        f"gravity {earth.gravity_model}, initial {args.initial}, dt = {dt!r} s",
        "time [s]: end of each computation step; first row: the initial state",
        "lat, lon [deg] and alt [m] above the WGS-84 ellipsoid; vn, ve, vd [m/s] Earth-relative "
        "velocity in NED",
        "roll, pitch, heading [deg]: z-y-x sequence; body axes x forward, y right, z down",
        "qw,qx,qy,qz: body -> NED quaternion, scalar first, Hamilton: x_NED = q o x_body o conj(q)",
    ]
