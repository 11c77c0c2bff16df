"""The input rules every front end applies before any work starts, so that bad input costs no data and no time.

The command line, the add-on's batch command and its operators call the same functions, so the same input
gets the same answer and the same message. Each ``check_*`` function takes one input, returns it normalised
(a float, an int, a :class:`~pathlib.Path`, arrays) and raises :class:`InputError`, a ``ValueError`` whose
message is one line naming the value or file and the physical reason. The file errors
(:class:`~.heightfield.HeightFieldError`, :class:`~.spectra.SpectrumError`, :class:`~.tablefile.TableFileError`)
are InputErrors too: one ``except InputError`` catches every refusal. NumPy and the standard library only
(no SciPy, colour-science or OpenEXR), so the add-on may call it while registering or drawing a panel.

``name`` is the label a message starts with: ``"--pixel-size-um"`` on the command line, ``"Pixel Size"`` in
the add-on. Lengths are µm, memory bytes. For example::

    try:
        dx = check_pixel_size_um(settings.pixel_size_um, "Pixel Size")
        resolution = check_resolution(settings.resolution, "chebyshev", settings.max_L, name="Resolution")
    except InputError as exc:
        report_error(str(exc))  # "Pixel Size 0 µm: a pixel size must be a positive, finite length; …"

Settings
    :func:`check_pixel_size_um`, :func:`check_height_um` (a full-scale height or range; None keeps a file's
    units), :func:`check_height_offset_um` (a pedestal), :func:`check_field_size_px` (the built-in field's
    side), :func:`check_sigma_s_um`,
    :func:`check_f0`, :func:`check_gain`, :func:`check_tolerance`.
Tables
    :func:`check_max_L` (tables to bake), :func:`check_L` (tables to use, of those that exist),
    :func:`check_resolution` (odd, ≥ 3, and the bake's memory). A table file's metadata has its own schema,
    :func:`.table_schema.check_table_description`.
Data
    :func:`check_height_range_um` (a height field's peak-to-valley range), :func:`check_directions`
    (direction pairs), :func:`check_illuminant` (a known name or a spectrum CSV, read by
    :func:`read_spectrum_csv`).
Files
    :func:`check_output_path` (not empty, UTF-8, not a folder, not an input, and its temporary file can be
    made beside it), :func:`check_output_folder`, :func:`check_blend_input`; :func:`.outputs.replacing`
    writes an output under a unique temporary name and leaves nothing behind on any failure or signal.
Memory
    :func:`available_memory_bytes` (what can be allocated now), :func:`check_memory`, the estimates
    :func:`bake_memory_bytes`, :func:`check_field_memory`, :func:`slice_bytes_per_pixel`,
    :func:`reference_bytes_per_pair`, and :func:`check_slice_size`.

A height field file's own units, without loading it into a bake, are :func:`.readers.file_units`.
"""
from __future__ import annotations

import contextlib
import math
import os
import sys
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from .outputs import temporary_beside


class InputError(ValueError):
    """An input refused before any work starts; the message is one line naming the value or file and why."""


#: The visible range of the spectral integrals (nm); docs/MODEL.md §1.
VISIBLE_RANGE_NM = (380.0, 780.0)
SHORTEST_WAVELENGTH_UM = VISIBLE_RANGE_NM[0] / 1000.0
#: Illuminants known by name (colour-science's spectra).
KNOWN_ILLUMINANTS = ("E", "D65", "A")
#: Pixel sizes (µm) a height field may have: 0.1 nm, the size of an atom, to 100 µm, where Nyquist keeps
#: visible diffraction within λ/(2·dx) < 0.002 of the mirror direction.
PIXEL_SIZE_RANGE_UM = (1e-4, 100.0)
#: Largest peak-to-valley height range (µm) whose phases 4π·range/λ are computed (3.3e4 rad at 380 nm).
MAX_HEIGHT_RANGE_UM = 1000.0
#: Sides (px) of the built-in procedural field: 16 px is the smallest field; a 4096² field already peaks
#: at 0.8 GB in a bake.
FIELD_SIZE_RANGE_PX = (16, 4096)
#: Tables one bake keeps: Method M (Chebyshev) converges to 1 % by L = 2–4; Method B (Taylor) comes as 2N+1
#: tables, and the paper's worst case needs 67.
MAX_TABLES = {"chebyshev": 8, "taylor": 199}
#: The texel grid's exponent p in u = E·(i/N)^p: 1 is linear, the paper's is 5, the add-on allows 8.
GRID_EXPONENT_RANGE = (1.0, 8.0)
#: Spectral power above this overflows float64 in the integrals (× CMFs, × 4πσs²/λ², summed over λ).
MAX_SPECTRAL_POWER = 1e30
#: Smallest Schlick F0: n = 1.002, a refractive index below any solid's (silica aerogel: 1.007, F0 1.2e-5);
#: relative units divide by F0², and below it the quotients leave float32's range.
MIN_F0 = 1e-6
#: What an output's name must end in, and what it holds.
OUTPUT_KINDS = {".exr": "OpenEXR tables", ".npy": "a NumPy array", ".png": "a PNG image", ".blend": "a Blender file"}
#: The first bytes of a .blend file: plain, gzip- or zstd-compressed.
BLEND_MAGIC = (b"BLENDER", b"\x1f\x8b", b"\x28\xb5\x2f\xfd")


# --------------------------------------------------------------------------- numbers

def _number(value, name: str, error: type[InputError] = InputError) -> float:
    """``value`` as a float (NaN and Inf included: the callers say why they are refused)."""
    if isinstance(value, bool):
        raise error(f"{name} {value!r}: not a number")
    try:
        return float(value)
    except (TypeError, ValueError):
        raise error(f"{name} {value!r}: not a number") from None


def _whole(value, name: str) -> int:
    """``value`` as an int; floats only when they are whole (a JSON 1e9)."""
    if isinstance(value, (int, np.integer)) and not isinstance(value, bool):
        return int(value)
    if isinstance(value, (float, np.floating)) and math.isfinite(value) and float(value).is_integer():
        return int(value)
    raise InputError(f"{name} {value!r}: not a whole number")


def check_pixel_size_um(value, name: str = "pixel size", error: type[InputError] = InputError) -> float:
    """A height field's pixel size in µm: finite, within :data:`PIXEL_SIZE_RANGE_UM`. Raises ``error``, an
    :class:`InputError` class (a height field's own checks pass :class:`~.heightfield.HeightFieldError`)."""
    dx = _number(value, name, error)
    low, high = PIXEL_SIZE_RANGE_UM
    if not (math.isfinite(dx) and dx > 0):
        raise error(f"{name} {dx:g} µm: a pixel size must be a positive, finite length; a nanostructure pixel "
                    f"is 0.005–1 µm")
    if not low <= dx <= high:
        raise error(f"{name} {dx:g} µm: a pixel size must lie within {low:g}–{high:g} µm; a nanostructure pixel "
                    f"is 0.005–1 µm "
                    f"(below {low:g} µm a sample is smaller than an atom; above {high:g} µm no visible "
                    f"diffraction is resolved)")
    return dx


def check_height_range_um(value, name: str = "height range") -> float:
    """A peak-to-valley height range in µm: finite, ≥ 0, at most :data:`MAX_HEIGHT_RANGE_UM`.

    The phases 2π·|w|·h/λ (|w| ≤ 2) must stay finite and resolvable in float32, as the bake computes them.
    """
    h = _number(value, name)
    if math.isnan(h) or h < 0:
        raise InputError(f"{name} {h:g} µm: must be a finite height ≥ 0")
    if h > MAX_HEIGHT_RANGE_UM:
        phase = 4.0 * math.pi * h / SHORTEST_WAVELENGTH_UM
        raise InputError(f"{name} {h:g} µm: at most {MAX_HEIGHT_RANGE_UM:g} µm can be computed; its diffraction "
                         f"phases 4π·h/λ would reach {phase:.2g} rad at {VISIBLE_RANGE_NM[0]:g} nm "
                         f"(a nanostructure spans 0.01–10 µm: nm entered as µm?)")
    return h


def check_height_offset_um(low: float, high: float, name: str = "heights") -> None:
    """The heights' lowest and highest values in µm: both within ±:data:`MAX_HEIGHT_RANGE_UM` of zero.

    Some phases use the heights as they are (Method B, Method BR), so a pedestal under the relief counts
    as much as the relief: beyond it the phases' rounding swallows a nanostructure's relief.
    """
    peak = max(abs(low), abs(high))
    if peak > MAX_HEIGHT_RANGE_UM:
        raise InputError(f"{name} reach {peak:.3g} µm from zero: at most {MAX_HEIGHT_RANGE_UM:g} µm can be computed, "
                         f"and a relief of {high - low:.3g} µm on a pedestal that high is lost in the phases' "
                         f"rounding (subtract the pedestal, or rescale the field to a height range)")


def check_height_um(value, name: str = "height") -> float | None:
    """A height setting in µm (an integer image's full scale, or the range a field is rescaled to).

    None (keep a file's own units) passes through; otherwise as :func:`check_height_range_um`.
    """
    return None if value is None else check_height_range_um(value, name)


def check_field_size_px(value, name: str = "field size") -> int:
    """The built-in field's side in pixels, within :data:`FIELD_SIZE_RANGE_PX`."""
    n = _whole(value, name)
    low, high = FIELD_SIZE_RANGE_PX
    if not low <= n <= high:
        raise InputError(f"{name} {n} px: the built-in field's side must be {low}–{high} px (a field needs {low} "
                         f"px a side; a {high}² field already peaks at 0.8 GB in a bake)")
    return n


def check_sigma_s_um(value, name: str = "σs", pixel_size_um: float | None = None,
                     patch_size_um: tuple[float, float] | None = None) -> float | None:
    """The coherence length σs in µm; None (the default, a quarter of the patch) passes through.

    With the field's pixel size and patch size (Lx, Ly) it must also lie within [dx, 2·min(Lx, Ly)]: below
    one pixel the window is not resolved by the samples; beyond twice the patch the window in frequency,
    ξf = 1/(2πσs), is narrower than the DFT's bin spacing 1/L and frequencies between bins see no spectrum.
    """
    if value is None:
        return None
    sigma = _number(value, name)
    if not (math.isfinite(sigma) and sigma > 0):
        raise InputError(f"{name} {sigma:g} µm: the coherence length must be a positive, finite length "
                         f"(default: a quarter of the patch)")
    if pixel_size_um is not None and sigma < pixel_size_um:
        raise InputError(f"{name} {sigma:g} µm: the coherence length must be at least one pixel "
                         f"({pixel_size_um:g} µm); a window narrower than a pixel is not resolved by the samples")
    if patch_size_um is not None and sigma > 2.0 * min(patch_size_um):
        raise InputError(f"{name} {sigma:g} µm: the coherence length must be at most twice the patch "
                         f"({2.0 * min(patch_size_um):g} µm); beyond it the coherence window is narrower than the "
                         f"spectrum's bin spacing and frequencies between bins see nothing")
    return sigma


def check_f0(value, name: str = "F0") -> float:
    """Schlick's F0, the reflectance at normal incidence: within [:data:`MIN_F0`, 1]."""
    f0 = _number(value, name)
    if not MIN_F0 <= f0 <= 1.0:
        raise InputError(f"{name} {f0:g}: the reflectance at normal incidence must lie in [{MIN_F0:g}, 1] (keratin "
                         f"and chitin: 0.04–0.05; {MIN_F0:g} is a refractive index of 1.002, below any solid's); "
                         f"relative units divide by it")
    return f0


def check_incidence_deg(value, name: str = "incidence angle") -> float:
    """A light's polar angle from the normal in degrees: within [0, 90)."""
    angle = _number(value, name)
    if not 0.0 <= angle < 90.0:
        raise InputError(f"{name} {angle:g}°: the incidence angle must lie in [0, 90) degrees from the normal "
                         f"(at 90° and beyond the light does not reach the surface)")
    return angle


def check_gain(value, name: str = "gain") -> float:
    """A display gain in relative units: positive and finite."""
    gain = _number(value, name)
    if not (math.isfinite(gain) and gain > 0):
        raise InputError(f"{name} {gain:g}: the display gain must be a positive, finite number of relative units "
                         f"(the paper shows slices at 4000 RU)")
    return gain


def check_tolerance(value, name: str = "tolerance") -> float:
    """An error tolerance relative to the peak: within (0, 1]."""
    tol = _number(value, name)
    if not 0.0 < tol <= 1.0:
        raise InputError(f"{name} {tol:g}: an error tolerance relative to the peak must lie in (0, 1] (1 % is 0.01)")
    return tol


def check_tiles(value, name: str = "tiles") -> int | str:
    """Coherence tiles: 'auto' or a whole number ≥ 1 (1: one window over the field)."""
    if isinstance(value, str) and value.strip().lower() == "auto":
        return "auto"
    try:
        count = int(value)
    except (TypeError, ValueError):
        count = 0
    if count < 1 or str(count) != str(value).strip():
        raise InputError(f"{name} {value!r}: expected 'auto' or a whole number of tiles ≥ 1 (1: one window over the "
                         f"field)")
    return count


# --------------------------------------------------------------------------- tables

def _method_limit(method: str) -> int:
    if method not in MAX_TABLES:
        raise InputError(f"method {method!r}: choose {' or '.join(MAX_TABLES)}")
    return MAX_TABLES[method]


def check_max_L(value, method: str, name: str = "max-L") -> int:
    """The number of tables a bake keeps: Chebyshev 1–8; Taylor 2N+1 (odd), at most 199."""
    limit = _method_limit(method)
    n = _whole(value, name)
    if not 1 <= n <= limit:
        raise InputError(f"{name} {n}: a {method} bake keeps 1–{limit} tables "
                         + ("(L = 2–4 already meets 1 % on real skins)" if method == "chebyshev"
                            else "(the paper's worst case needs 67)"))
    if method == "taylor" and n % 2 == 0:
        raise InputError(f"{name} {n}: Taylor (Method B) tables come as 2N+1, an odd count (1, 3, 5, …, {limit})")
    return n


def check_L(value, method: str, available: int, name: str = "L") -> int:
    """The number of tables a shader or evaluator sums, of the ``available`` ones (Taylor: odd)."""
    _method_limit(method)
    n = _whole(value, name)
    if not 1 <= n <= available:
        raise InputError(f"{name} {n}: the tables hold {available}, so L must be 1–{available}")
    if method == "taylor" and n % 2 == 0:
        raise InputError(f"{name} {n}: Taylor (Method B) tables are used as 2N+1, an odd count")
    return n


def bake_memory_bytes(resolution: int, method: str, tables: int, nodes: int | None = None) -> int:
    """About the peak memory (bytes) of a bake of ``resolution``² texels keeping ``tables`` tables.

    Method M holds its samples at ``nodes`` Chebyshev nodes (at least tables + 1; more for stiff fields) and
    their transform in float64; Method B its products of every Taylor order pair. Within 20 % of the
    measured peak (``tests/test_validation.py``).
    """
    texels = int(resolution) ** 2
    if method == "taylor":
        return texels * (100 * tables + 64)
    nodes = tables + 1 if nodes is None else nodes
    return texels * (72 * (nodes + 2) + 12 * tables)


def check_resolution(value, method: str = "chebyshev", tables: int = MAX_TABLES["chebyshev"],
                     nodes: int | None = None, name: str = "table resolution") -> int:
    """Texels per table axis, 2N+1: odd, at least 3, and a bake that fits this machine's memory."""
    n = _whole(value, name)
    if n < 3 or n % 2 == 0:
        raise InputError(f"{name} {n}: must be odd and at least 3 (2N+1 texels per axis, e.g. 251 or 501)")
    check_memory(bake_memory_bytes(n, method, tables, nodes),
                 f"{name} {n}: a {method} bake of {n}² texels and {tables} tables")
    return n


# --------------------------------------------------------------------------- data

def check_directions(directions, source: str = "directions") -> tuple[np.ndarray, np.ndarray]:
    """Direction pairs (P, 6), ωi then ωv: real numbers, finite unit vectors. Returns (ωi, ωv) in float64."""
    if not isinstance(directions, np.ndarray):
        raise InputError(f"{source}: not a single array (an .npz archive?); expected shape (P, 6)")
    kind = directions.dtype
    if kind == np.bool_ or not (np.issubdtype(kind, np.floating) or np.issubdtype(kind, np.integer)):
        raise InputError(f"{source}: dtype {kind} is not real numbers; directions are (P, 6) floats, ωi then ωv")
    if directions.ndim != 2 or directions.shape[1] != 6 or directions.shape[0] == 0:
        raise InputError(f"{source}: directions must have shape (P, 6) (ωi then ωv), P ≥ 1, got {directions.shape}")
    directions = directions.astype(np.float64)
    if not np.isfinite(directions).all():
        raise InputError(f"{source}: directions hold NaN or Inf")
    norms = np.linalg.norm(directions.reshape(-1, 2, 3), axis=-1)
    worst = float(np.abs(norms - 1.0).max())
    if worst > 1e-6:
        raise InputError(f"{source}: directions must be unit vectors (max |‖ω‖ − 1| = {worst:.1e})")
    return directions[:, :3], directions[:, 3:]


def read_spectrum_csv(path) -> tuple[np.ndarray, np.ndarray]:
    """(wavelength_nm, value) rows of a spectrum CSV, sorted by wavelength; every problem an InputError.

    Rows of ``nm, value`` (a header and ``#`` comments allowed); wavelengths positive, values finite, ≥ 0 and at
    most :data:`MAX_SPECTRAL_POWER` (only the spectrum's shape matters), with some power in 380–780 nm.
    """
    path = Path(path)
    if path.is_dir():
        raise InputError(f"{path}: is a folder, not an illuminant file")
    if not path.is_file():
        raise InputError(f"{path}: no such illuminant file (known illuminants: {', '.join(KNOWN_ILLUMINANTS)})")
    try:
        rows = np.genfromtxt(path, delimiter=",", comments="#", invalid_raise=True)
    except (ValueError, OSError) as exc:
        reason = " ".join(str(exc).split())[:120]
        raise InputError(f"{path}: cannot read the spectrum as 'nm, value' CSV: {reason}") from exc
    rows = np.atleast_2d(rows)
    rows = rows[~np.isnan(rows).all(axis=1)]  # a header line parses as NaN
    if rows.ndim != 2 or rows.shape[1] != 2 or len(rows) == 0:
        raise InputError(f"{path}: expected two columns 'wavelength_nm, value', got shape {rows.shape}")
    if not np.isfinite(rows).all():
        raise InputError(f"{path}: the spectrum holds NaN or Inf values")
    if (rows[:, 0] <= 0).any():
        raise InputError(f"{path}: wavelengths must be positive (nm)")
    if (rows[:, 1] < 0).any():
        raise InputError(f"{path}: spectral power must be non-negative")
    peak = float(rows[:, 1].max())
    if peak > MAX_SPECTRAL_POWER:
        raise InputError(f"{path}: spectral power up to {peak:.3g} overflows the spectral integrals (at most "
                         f"{MAX_SPECTRAL_POWER:g}); only the spectrum's shape matters, so rescale it")
    order = np.argsort(rows[:, 0])
    lam, value = rows[order, 0], rows[order, 1]
    low, high = VISIBLE_RANGE_NM
    inside = (value > 0) & (lam >= low) & (lam <= high)
    # Power inside comes from a sample inside, or from a segment that crosses one of the range's ends.
    if not (inside.any() or np.interp([low, high], lam, value, left=0.0, right=0.0).any()):
        raise InputError(f"{path}: the spectrum has no power over {low:g}–{high:g} nm")
    return lam, value


def check_illuminant(value, name: str = "illuminant") -> str:
    """A known illuminant (any case: returned as E, D65 or A) or a readable spectrum CSV (returned as given)."""
    text = value if isinstance(value, str) else ""
    if not text.strip():
        raise InputError(f"{name} {value!r}: give {', '.join(KNOWN_ILLUMINANTS)} or a 'nm, value' CSV file")
    if text.upper() in KNOWN_ILLUMINANTS:
        return text.upper()
    if not Path(text).exists():
        raise InputError(f"{name} {text!r}: neither a known illuminant ({', '.join(KNOWN_ILLUMINANTS)}) nor an "
                         f"existing 'nm, value' CSV file")
    read_spectrum_csv(text)
    return text


# --------------------------------------------------------------------------- files

def _same_file(a: Path, b: Path) -> bool:
    """Whether two paths name one file (symlinks and hard links resolved)."""
    with contextlib.suppress(OSError):
        if a.exists() and b.exists():
            return os.path.samefile(a, b)
    return a.resolve() == b.resolve()


def _writable_folder(folder: Path) -> bool:
    return folder.is_dir() and os.access(folder, os.W_OK | os.X_OK)


def _printable(text: str) -> str:
    """``text`` with the bytes of a non-UTF-8 file name shown as escapes (a message must print)."""
    return text.encode("utf-8", "backslashreplace").decode("utf-8")


def _check_creatable(path: Path, name: str) -> None:
    """Make and remove the temporary file an output is written under (:func:`.outputs.replacing`), so that a
    name too long with its suffix, a read-only mount, /proc or /sys is refused before the work."""
    try:
        temporary_beside(path).unlink()
    except OSError as exc:
        raise InputError(f"{name} {path}: cannot create a file there ({exc.strerror or exc})") from None


def check_output_path(value, inputs: Iterable = (), suffix: str | None = None, name: str = "output") -> Path:
    """A file a command will write: a UTF-8 name ending in ``suffix``, not a folder, in an existing writable
    folder where its temporary file can be made, and not any of ``inputs`` (paths; None and non-files are
    skipped) after resolving links."""
    text = "" if value is None else os.fspath(value)
    if not text.strip():
        raise InputError(f"{name} path is empty: give a file name")
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        raise InputError(f"{name} {_printable(text)}: the name is not valid UTF-8; give a name a file manager and "
                         f"the messages can show") from None
    path = Path(text)
    if suffix is not None and path.suffix.lower() != suffix:
        raise InputError(f"{name} {path}: this writes {OUTPUT_KINDS.get(suffix, suffix)}; its name must end in "
                         f"{suffix}")
    try:
        return _check_output_file(path, inputs, name)
    except OSError as exc:  # a name too long to even look up
        raise InputError(f"{name} {path}: cannot create a file there ({exc.strerror or exc})") from None


def _check_output_file(path: Path, inputs: Iterable, name: str) -> Path:
    if path.is_dir():
        raise InputError(f"{name} {path}: is a folder; give a file name")
    if path.exists() and not os.access(path, os.W_OK):
        raise InputError(f"{name} {path}: the file is read-only; it is not replaced")
    folder = path.parent
    if not folder.is_dir():
        raise InputError(f"{name} {path}: the folder {folder} does not exist")
    if not _writable_folder(folder):
        raise InputError(f"{name} {path}: the folder {folder} is not writable")
    for source in inputs:
        if source is not None and Path(source).is_file() and _same_file(path, Path(source)):
            raise InputError(f"{name} {path}: is also an input of this command ({source}); writing it would destroy "
                             f"the input")
    _check_creatable(path, name)
    return path


def check_output_folder(value, name: str = "output folder") -> Path:
    """A folder a command will create (with its parents) or fill: not a file, and writable."""
    text = "" if value is None else os.fspath(value)
    if not text.strip():
        raise InputError(f"{name} path is empty: give a folder")
    path = Path(text)
    if path.exists() and not path.is_dir():
        raise InputError(f"{name} {path}: is a file, not a folder")
    existing = next(p for p in (path, *path.absolute().parents) if p.exists())
    if not _writable_folder(existing):
        raise InputError(f"{name} {path}: {existing} is not a writable folder")
    return path


def check_blend_input(value, name: str = "blend file") -> Path:
    """An existing .blend file to open (name and first bytes checked)."""
    text = "" if value is None else os.fspath(value)
    path = Path(text)
    if not text.strip() or not path.is_file():
        raise InputError(f"{name} {text!r}: no such file")
    if path.suffix.lower() != ".blend":
        raise InputError(f"{name} {path}: not a .blend file (its name ends in {path.suffix or 'nothing'!r})")
    try:
        with open(path, "rb") as handle:
            head = handle.read(7)
    except OSError as exc:
        raise InputError(f"{name} {path}: cannot be read ({exc.strerror})") from None
    if not head.startswith(BLEND_MAGIC):
        raise InputError(f"{name} {path}: not a Blender file (it does not start with BLENDER)")
    return path


# --------------------------------------------------------------------------- memory

def _meminfo_available() -> int | None:
    """Linux's estimate of the memory that can be allocated without swapping (MemAvailable), in bytes."""
    with contextlib.suppress(OSError, ValueError), open("/proc/meminfo", encoding="ascii") as handle:
        for line in handle:
            if line.startswith("MemAvailable:"):
                return int(line.split()[1]) * 1024
    return None


def _cgroup_headroom() -> int | None:
    """What a cgroup v2 memory limit (a container, a SLURM job) still allows, in bytes; None without one."""
    with contextlib.suppress(OSError, ValueError):
        limit = Path("/sys/fs/cgroup/memory.max").read_text().strip()
        if limit != "max":
            return max(int(limit) - int(Path("/sys/fs/cgroup/memory.current").read_text()), 0)
    return None


def available_memory_bytes() -> int | None:
    """The memory this process can allocate now, in bytes: the system's available memory (not its total,
    which other programs share), within a container's limit; None where the system does not say."""
    known = [n for n in (_meminfo_available(), _cgroup_headroom()) if n is not None]
    if known:
        return min(known)
    with contextlib.suppress(AttributeError, ValueError, OSError):
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    if sys.platform == "win32":
        import ctypes

        class MemoryStatus(ctypes.Structure):
            _fields_ = [("length", ctypes.c_ulong), ("load", ctypes.c_ulong)] + [
                (field, ctypes.c_ulonglong) for field in ("total", "available", "page_total", "page_free",
                                                          "virtual_total", "virtual_free", "extended")]

        status = MemoryStatus(length=ctypes.sizeof(MemoryStatus))
        if ctypes.windll.kernel32.GlobalMemoryStatusEx(ctypes.byref(status)):
            return int(status.available)
    return None


def _size(nbytes: float) -> str:
    for unit in ("bytes", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if nbytes < 1024 or unit == "PiB":
            return f"{nbytes:.3g} {unit}"
        nbytes /= 1024
    raise AssertionError("unreachable")


def check_memory(nbytes: float, subject: str) -> None:
    """Refuse work whose memory estimate exceeds the memory available now."""
    available = available_memory_bytes()
    if available is not None and nbytes > available:
        raise InputError(f"{subject} needs about {_size(nbytes)}, more than the {_size(available)} of memory "
                         f"available on this machine")


#: Peak bytes per height-field sample of reading a field and baking it: float64 heights, their copies while
#: reading, the complex128 spectra (Method B measured 89–99 B a sample at 256²–1024², Method M 33–70).
FIELD_BYTES_PER_SAMPLE = 100


def check_field_memory(samples: int | None, subject: str) -> None:
    """Refuse a height field whose reading and bake would not fit the memory available now (``samples`` from
    the file's header, :func:`.field_header.field_pixels`; None: unknown, the reader decides)."""
    if samples is not None:
        check_memory(samples * FIELD_BYTES_PER_SAMPLE, f"{subject}: a field of {samples:,} samples")


def reference_bytes_per_pair(wavelengths: int, band_bins: int) -> int:
    """Method BR's working memory per direction pair (bytes): its window weights over ``band_bins`` DFT bins
    per axis at each of ``wavelengths`` wavelengths."""
    return 8 * wavelengths * (6 * band_bins + 4)


def slice_bytes_per_pixel(L: int | None = None, wavelengths: int = 0, band_bins: int = 0) -> float:
    """Memory per pixel of a BRDF slice (bytes): through L tables, or (L None) by Method BR."""
    if L is not None:
        return 8.0 * (37 + L)
    return 104.0 + math.pi / 4.0 * reference_bytes_per_pair(wavelengths, band_bins)


def check_slice_size(value, bytes_per_pixel: float, name: str = "slice size") -> int:
    """A slice image's side in pixels: at least 1, and its working memory within this machine's."""
    n = _whole(value, name)
    if n < 1:
        raise InputError(f"{name} {n}: a slice image needs at least 1 pixel a side")
    check_memory(n * n * bytes_per_pixel, f"{name} {n}: a {n}² slice")
    return n
