"""What every subcommand shares: one-line errors, the JAX set-up and its compilation cache,
algorithm specifications, the log-reading options, progress bars, plots."""

from __future__ import annotations

import argparse
import contextlib
import logging
import math
import os
import sys
import tempfile
import warnings

__all__ = [
    "CliError",
    "Parser",
    "setup_jax",
    "parse_algorithm",
    "add_log_options",
    "open_reader",
    "progress_bar",
    "finite_float",
    "positive_int",
    "save_plot",
    "outputs",
]

DEFAULT_ALGORITHM = "lebedev:2,1,0,2,1"
NAMED = {
    "default": DEFAULT_ALGORITHM,
    "lebedev2": DEFAULT_ALGORITHM,
    "lebedev1": "lebedev:1,1,0,0,-1",
    "lebedev3": "lebedev:3,1,0,3,2",
    "uncompensated": "uncompensated:1",
}
MAX_ROWS = 10**7  # in-memory commands (built-in motions): beyond this, stream a log instead


class CliError(Exception):
    """A user error: printed as one line, exit status 2."""


class Parser(argparse.ArgumentParser):
    """argparse, with usage errors as one line on stderr and exit status 2."""

    def error(self, message):
        raise CliError(f"{self.prog}: {message} (see {self.prog} --help)")


def finite_float(text: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(x):
        raise argparse.ArgumentTypeError(f"{text!r} is not a finite number")
    return x


def positive_float(text: str) -> float:
    x = finite_float(text)
    if x <= 0:
        raise argparse.ArgumentTypeError(f"{text!r} is not positive")
    return x


def positive_int(text: str) -> int:
    try:
        n = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if n < 1:
        raise argparse.ArgumentTypeError(f"{text!r} is not a positive integer")
    return n


def cache_dir() -> str:
    """The persistent compilation cache: $DQNAV_CACHE_DIR, else the user cache directory."""
    if os.environ.get("DQNAV_CACHE_DIR"):
        return os.environ["DQNAV_CACHE_DIR"]
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    if sys.platform == "darwin":
        base = os.path.join(os.path.expanduser("~"), "Library", "Caches")
    elif os.name == "nt":
        base = os.environ.get("LOCALAPPDATA", base)
    return os.path.join(base, "dqnav", "jax-cache")


def initial_state(values, earth, dtype):
    """nav.initial_state of the 9 numbers LAT, LON, ALT, VN, VE, VD, ROLL, PITCH, HEADING
    (degrees, m, m/s) as one compiled program, its checks under ``dqnav.checked`` raised
    here: eagerly it is some forty one-operation programs, each loaded from the compilation
    cache at ~10 ms (a third of a second of every run)."""
    import jax
    import numpy as np

    import dqnav
    from dqnav import nav

    def state(v):
        return nav.initial_state(v[0], v[1], v[2], v[3:6], v[6:9], earth=earth, dtype=dtype)

    err, x0 = jax.jit(dqnav.checked(state))(np.asarray(values, dtype))
    err.throw()
    return x0


_COLUMNS = []


def trajectory_columns(tr):
    """lat, lon, alt, v_NED, roll, pitch, heading, q (..., 14) of a NavTrajectory: one
    compiled program per shape instead of one per operation of the views."""
    if not _COLUMNS:
        import jax
        import jax.numpy as jnp

        def columns(tr):
            views = (tr.lat[..., None], tr.lon[..., None], tr.alt[..., None], tr.velocity_ned)
            return jnp.concatenate([*views, tr.rph, tr.quaternion], axis=-1)

        _COLUMNS.append(jax.jit(columns))
    return _COLUMNS[0](tr)


def setup_jax(args) -> None:
    """float64 unless --float32; JAX's persistent compilation cache unless --no-cache.

    With ``DQNAV_CACHE_REPORT=1`` the number of cache hits and misses is printed on stderr at
    exit (how the tests see the cache being used)."""
    import jax

    jax.config.update("jax_enable_x64", not getattr(args, "float32", False))
    if getattr(args, "no_cache", False):
        return
    path = cache_dir()
    try:
        os.makedirs(path, exist_ok=True)
        with tempfile.TemporaryFile(dir=path):  # writable? (os.access misses read-only mounts)
            pass
    except OSError as e:  # a read-only home: run without the cache
        note(args, f"the compilation cache {path!r} cannot be written ({e.strerror}): not used")
        return
    jax.config.update("jax_compilation_cache_dir", path)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    if os.environ.get("DQNAV_CACHE_REPORT") == "1":
        import atexit

        import jax.monitoring

        counts = {"hits": 0, "misses": 0}

        def listen(event, **kwargs):
            if event == "/jax/compilation_cache/cache_hits":
                counts["hits"] += 1
            elif event == "/jax/compilation_cache/cache_misses":
                counts["misses"] += 1

        jax.monitoring.register_event_listener(listen)
        atexit.register(
            lambda: print(
                f"dqnav cache: {counts['hits']} hits, {counts['misses']} misses in {path}",
                file=sys.stderr,
            )
        )


def _ints(text, spec):
    try:
        return [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise CliError(f"--algorithm {spec!r}: the parameters must be integers") from None


def parse_algorithm(spec: str):
    """An algorithm from ``lebedev:k,I,i,J,j[,history]``, ``uncompensated:k``,
    ``bilinear:k,history:c_ab;…`` (strict upper triangle, row by row) or a name in
    :data:`NAMED`."""
    import numpy as np

    import dqnav

    spec = spec.strip()
    full = NAMED.get(spec, spec)
    name, _, rest = full.partition(":")
    try:
        if name == "lebedev":
            v = _ints(rest, spec)
            if len(v) not in (5, 6):
                raise CliError(f"--algorithm {spec!r}: lebedev takes k,I,i,J,j[,history]")
            return dqnav.lebedev(*v)
        if name == "uncompensated":
            v = _ints(rest or "1", spec)
            if len(v) not in (1, 2):
                raise CliError(f"--algorithm {spec!r}: uncompensated takes k[,history]")
            return dqnav.uncompensated(*v)
        if name == "bilinear":
            head, _, coefs = rest.partition(":")
            v = _ints(head, spec)
            if len(v) != 2:
                raise CliError(f"--algorithm {spec!r}: bilinear takes k,history:c12,c13,…")
            k, hist = v
            W = k + hist
            try:
                c = [float(x) for x in coefs.replace(";", ",").split(",") if x.strip()]
            except ValueError:
                raise CliError(f"--algorithm {spec!r}: coefficients must be numbers") from None
            if len(c) != W * (W - 1) // 2 or not all(math.isfinite(x) for x in c):
                raise CliError(
                    f"--algorithm {spec!r}: bilinear k={k}, history={hist} needs "
                    f"{W * (W - 1) // 2} finite coefficients (strict upper triangle of the "
                    f"{W}x{W} C, row by row), got {len(c)}"
                )
            C = np.zeros((W, W))
            C[np.triu_indices(W, 1)] = c
            return dqnav.bilinear(k, C, hist)
    except (ValueError, TypeError) as e:
        raise CliError(f"--algorithm {spec!r}: {e}") from None
    raise CliError(
        f"--algorithm {spec!r}: expected lebedev:k,I,i,J,j, uncompensated:k, "
        f"bilinear:k,history:c12,… or one of {', '.join(NAMED)}"
    )


def add_common(p, *, plot=True, out=True):
    if out:
        p.add_argument("--out", metavar="OUT", help="output file (.csv or .npz)")
    if plot:
        p.add_argument("--plot", metavar="PNG", help="write plots to this PNG file")
    p.add_argument("--quiet", action="store_true", help="no progress bar or notes on stderr")
    p.add_argument("--float32", action="store_true", help="integrate in float32 (x64 off)")
    p.add_argument(
        "--no-cache",
        action="store_true",
        help="do not use JAX's persistent compilation cache (" + cache_dir() + ")",
    )


def io_choices(name: str) -> list[str]:
    """``dqnav.io.FORMATS``, ``RULES`` or ``GNSS_FORMATS``: the library's own lists,
    so that a format or rule the library gains is a choice of the command at once."""
    from dqnav import io

    return list(getattr(io, name))


def add_log_options(p, positional=True):
    if positional:
        p.add_argument("log", metavar="LOG", help="IMU log: file, or gnss-ins-sim directory")
    p.add_argument(
        "--format",
        choices=io_choices("FORMATS"),
        help="log format (default: from the extension and header)",
    )
    p.add_argument(
        "--kind",
        choices=["rate", "increment"],
        help="rate samples or increments (default: from the column names)",
    )
    p.add_argument(
        "--gyro-units",
        metavar="U",
        help="rad/s | deg/s (rates), rad | deg (increments); default: header or SI",
    )
    p.add_argument(
        "--accel-units",
        metavar="U",
        help="m/s^2 | g (rates), m/s | g (increments); default: header or SI",
    )
    p.add_argument(
        "--columns",
        metavar="MAP",
        help="column names, e.g. time=t,gyro_x=wx,… (dqnav name=file name)",
    )
    p.add_argument(
        "--rule",
        choices=io_choices("RULES"),
        default="cubic",
        help="rates → increments rule (default cubic, O(h^5) per increment)",
    )
    p.add_argument(
        "--max-gap",
        type=positive_float,
        default=2.5,
        metavar="X",
        help="refuse intervals longer than X nominal intervals (default 2.5)",
    )
    p.add_argument(
        "--no-unit-check",
        action="store_true",
        help="skip the magnitude checks that catch wrong units",
    )
    p.add_argument(
        "--chunk-steps",
        type=positive_int,
        default=4096,
        metavar="N",
        help="computation steps per integration call (memory bound; default 4096)",
    )


def parse_columns(text):
    if not text:
        return None
    out = {}
    for item in text.split(","):
        name, eq, col = item.partition("=")
        if not eq or not name.strip() or not col.strip():
            raise CliError(f"--columns: {item!r} is not NAME=COLUMN")
        out[name.strip()] = col.strip()
    return out


def open_reader(args, chunk_rows: int = 1 << 16):
    from dqnav import io

    return io.open_log(
        args.log,
        args.format,
        kind=args.kind,
        columns=parse_columns(args.columns),
        gyro_units=args.gyro_units,
        accel_units=args.accel_units,
        chunk_rows=chunk_rows,
    )


def checks(args):
    from dqnav import io

    return io.LogChecks(max_gap=args.max_gap, units_check=not args.no_unit_check)


def progress_bar(args, total, unit):
    """tqdm on stderr; silent with --quiet or when stderr is not a terminal."""
    from tqdm import tqdm

    disable = args.quiet or not sys.stderr.isatty()
    return tqdm(
        total=total,
        unit=unit,
        unit_scale=True,
        file=sys.stderr,
        disable=disable,
        leave=False,
        desc=args.command,
    )


def note(args, text):
    if not getattr(args, "quiet", False):
        print(f"dqnav {args.command}: {text}", file=sys.stderr)


@contextlib.contextmanager
def quiet_if(quiet: bool):
    """With ``quiet``: no Python warnings and no JAX log lines below errors inside the block
    (--quiet means quiet); filters and levels restored after it."""
    if not quiet:
        yield
        return
    logger = logging.getLogger("jax")
    level = logger.level
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        logger.setLevel(logging.ERROR)
        try:
            yield
        finally:
            logger.setLevel(level)


def outputs(args, out_ext=(".csv", ".npz")):
    """The --out and --plot of a command, as :func:`dqnav.cli._files.check_files` takes them."""
    return {
        "--out": (getattr(args, "out", None), out_ext),
        "--plot": (getattr(args, "plot", None), (".png",)),
    }


def save_plot(fig, path):
    """Save a matplotlib figure as PNG, atomically."""
    from dqnav.io import atomic_output

    if not str(path).lower().endswith(".png"):
        raise CliError(f"--plot {path!r}: the plot file must end in .png")
    with atomic_output(path, "wb") as f:
        fig.savefig(f, format="png", dpi=110)


def figure(rows: int):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(rows, 1, figsize=(8, 2.6 * rows), sharex=True, squeeze=False)
    return fig, axes[:, 0]
