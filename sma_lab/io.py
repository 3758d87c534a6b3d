"""Files in and out: the shipped data, loaders with schema checks, presets as JSON, atomic writes.

- ``DATA_DIR``: the data shipped inside the package (sma_lab/data, found through
  importlib.resources, so an installed wheel has them too).
- ``load_rig_csv(path)``: the virtual rig's identification record (data/rig_identification.csv),
  checked column by column: names, units, numbers, NaN and monotonic time.
- ``load_table(path, columns=None)``: a user's whitespace- or comma-separated table with one
  header row (e.g. the NiTi Flexinol files: ``Temperature Strain Stress``).
- ``rig_csv_text`` / ``write_rig_csv``: the CSV the ``sma-lab rig-data`` command writes, with
  fixed float formatting so the same seed gives the same bytes; ``rig_csv_row`` and
  ``RIG_CSV_HEADER`` are its line formats (the serial bench's run logs use them too).
- ``save_preset`` / ``load_preset``: a Preset as JSON.
- ``atomic_write_text`` / ``atomic_write_bytes`` / ``publish``: every file the kit writes goes
  through them (temporary file + rename, the old file's mode kept, no temporary file left).
- ``json_text``: strict JSON (no NaN/Infinity); every JSON file the kit writes is strict (through
  here, or json.dumps with allow_nan=False where a file has a layout of its own); ``read_json``.
- ``check_output_file`` / ``check_output_dir``: where a command will write, checked before its
  work starts (writable, not the input, not a folder or a file in the way).

Every error is a ValueError naming the file (and the line and the column where there is one), or
a FileExistsError (an OSError) for a file that would be replaced without ``overwrite``.
"""

from __future__ import annotations

import codecs
import csv
import json
import math
import os
import secrets
import shlex
import stat
import tempfile
import warnings
from array import array
from dataclasses import dataclass
from importlib.resources import files
from pathlib import Path

import numpy as np

from .params import Preset, preset_from_dict, preset_to_dict

DATA_DIR = Path(str(files("sma_lab").joinpath("data")))
RIG_CSV = DATA_DIR / "rig_identification.csv"
RIG_DATA_TS = 0.01  # [s] the identification file's sampling period (the bench logs at 100 Hz)

# column in the file, unit, format, factor from the record's SI unit to the file's unit
RIG_CSV_COLUMNS = (
    ("time_s", "s", "{:.3f}", 1.0),
    ("current_A", "A", "{:.4f}", 1.0),
    ("temperature_degC", "degC", "{:.3f}", 1.0),
    ("length_mm", "mm", "{:.4f}", 1e3),
    ("stiffness_N_per_m", "N/m", "{:.4f}", 1.0),
)
_RECORD_FIELD = {"length_mm": "length_m"}  # file column -> RigRecord field where they differ
RIG_CSV_HEADER = ",".join(c[0] for c in RIG_CSV_COLUMNS)


def rig_csv_row(time_s, current_A, temperature_degC, length_m, stiffness_N_per_m) -> str:
    """One data line of a rig CSV, in the file's units and fixed formats (RIG_CSV_COLUMNS).

    Parameters
    ----------
    time_s : float
        Time [s].
    current_A : float
        Current held from this sample to the next [A].
    temperature_degC : float
        Thermocouple reading [degC].
    length_m : float
        Spring length [m] (written in mm).
    stiffness_N_per_m : float
        Stiffness by eq. 16 [N/m].

    Returns
    -------
    str
        The line without its newline, e.g. ``0.100,1.0000,20.128,60.4400,80.5683``.
    """
    values = (time_s, current_A, temperature_degC, length_m, stiffness_N_per_m)
    return ",".join(fmt.format(v * factor) for (_, _, fmt, factor), v in zip(RIG_CSV_COLUMNS, values,
                                                                             strict=True))


# --- generic reading ----------------------------------------------------------------------------
# Text files as users have them: UTF-8 with or without a BOM, else Latin-1 (every byte is a
# Latin-1 character, so a header written by a Windows or older tool reads as it was meant);
# LF, CRLF or CR line ends; fields optionally in double quotes. UTF-16/32 (a BOM) and NUL bytes
# are refused with one line: the table would otherwise arrive as garbage names.
_WIDE_BOMS = (codecs.BOM_UTF32_LE, codecs.BOM_UTF32_BE, codecs.BOM_UTF16_LE, codecs.BOM_UTF16_BE)


def _open_binary(path):
    """(path, binary file object); a missing, unreadable or folder path is a ValueError naming it."""
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"{path}: is a folder, not a file")
    try:
        return path, open(path, "rb")  # closed by the caller's with
    except FileNotFoundError:
        raise ValueError(f"{path}: no such file") from None
    except PermissionError:
        raise ValueError(f"{path}: cannot read it (permission denied)") from None
    except OSError as e:
        raise ValueError(f"{path}: cannot read it ({e.strerror or e})") from None


def _text_lines(path: Path, fh):
    """(line number, text) for every line of a binary file (module notes on encodings and ends)."""
    no = 0
    first = True
    try:
        for raw in fh:
            if first:
                first = False
                if raw.startswith(_WIDE_BOMS):
                    raise ValueError(f"{path}: the file is UTF-16 or UTF-32 text; save it as UTF-8 "
                                     "(or Latin-1) and try again")
                if raw.startswith(codecs.BOM_UTF8):
                    raw = raw[len(codecs.BOM_UTF8):]
            body = raw.rstrip(b"\r\n")
            for piece in body.split(b"\r") if b"\r" in body else (body,):  # CR-only line ends
                no += 1
                if b"\x00" in piece:
                    raise ValueError(f"{path}, line {no}: a NUL byte: this is not a text table (a UTF-16 "
                                     "or binary file?)")
                try:
                    yield no, piece.decode("utf-8")
                except UnicodeDecodeError:
                    yield no, piece.decode("latin-1")
    except OSError as e:
        raise ValueError(f"{path}: cannot read it ({e.strerror or e})") from None


def _split_quoted(s: str, sep: str) -> list[str]:
    """Fields of a line with double-quoted fields (csv rules for ',', shell-like for whitespace)."""
    if sep == ",":
        return [f.strip() for f in next(csv.reader([s], skipinitialspace=True))]
    try:
        return shlex.split(s, posix=True)
    except ValueError:  # an unbalanced quote: let the field checks report the line
        return s.split()


def _split(s: str, sep: str) -> list[str]:
    if '"' in s:
        return _split_quoted(s, sep)
    return s.split() if sep == "whitespace" else [f.strip() for f in s.split(sep)]


def _is_number(s: str) -> bool:
    try:
        float(s)
    except ValueError:
        return False
    return True


@dataclass
class _Table:
    """A parsed table: header names and line, data (rows, columns), its comment lines (before the
    header, and among or after the data rows: a bench log ends with one)."""

    path: Path
    names: list
    header_line: int
    data: np.ndarray
    comments: list
    _lines: np.ndarray | None = None

    def line(self, i: int) -> int:
        """The file's line number of data row i (found by a second pass when the fast reader ran)."""
        if self._lines is None:
            self._lines = _data_line_numbers(self.path, self.header_line)
        return int(self._lines[i])


def _data_line_numbers(path: Path, header_line: int) -> np.ndarray:
    nos = array("q")
    path, fh = _open_binary(path)
    with fh:
        for no, line in _text_lines(path, fh):
            s = line.strip()
            if no > header_line and s and not s.startswith("#"):
                nos.append(no)
    return np.frombuffer(nos, dtype=np.int64)


def _fast_rows(path: Path, header_line: int, sep: str, n: int) -> np.ndarray | None:
    """The data rows by numpy's C reader, or None when it declines (the careful reader then runs
    and names the problem, if there is one). Accepted only what the careful reader would read
    the same way: no comments among the data, n numbers on every line."""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # "input contained no data"
            data = np.loadtxt(path, delimiter="," if sep == "," else None, comments=None, quotechar='"',
                              skiprows=header_line, encoding="latin-1", ndmin=2, dtype=float)
    except (ValueError, OSError):
        return None
    if data.size == 0 or data.shape[1] != n:
        return None
    return data


def _read_table(path, sep: str | None = None, columns=None) -> _Table:
    """Read and check a delimited table with one header row (sep None: ',' if the header has one).

    The header is read line by line (encodings, BOM, quotes: module notes); the data rows by
    numpy's C reader when the file is plain, else by a careful line-by-line reader that names
    the line and the column of a problem. Memory is 8 bytes per number either way. With columns
    given, a missing one is reported as soon as the header is read.
    """
    path, fh = _open_binary(path)
    comments = []
    with fh:
        lines = _text_lines(path, fh)
        for no, line in lines:  # noqa: B007 -- no and s are the header's, used after the loop
            s = line.strip()
            if not s:
                continue
            if s.startswith("#"):
                comments.append(s)
                continue
            break
        else:
            raise ValueError(f"{path}: no header row (only comments or empty lines)")
        if sep is None:
            sep = "," if "," in s else "whitespace"
        names = _split(s, sep)
        if len(names) == 1 and any(c in s for c in ";|"):  # another separator: say so, not "not a number"
            raise ValueError(f"{path}, line {no}: one header field, {s[:40]!r}: separate the columns "
                             "by commas or whitespace")
        _check_header(path, no, names, columns)
        table = _Table(path, names, no, None, comments)
        table.data = _fast_rows(path, no, sep, len(names))
        if table.data is None:
            table.data, table._lines = _careful_rows(path, lines, names, sep, comments)
    bad = ~np.isfinite(table.data)
    if bad.any():
        i, j = np.argwhere(bad)[0]
        raise ValueError(f"{path}, line {table.line(i)}, column {names[j]!r}: {table.data[i, j]} "
                         "(NaN and inf are not allowed)")
    return table


def _careful_rows(path: Path, lines, names: list, sep: str, comments: list):
    """(data, line numbers) of the rest of lines, every field checked; errors name line and column.
    Comment lines met on the way are appended to comments."""
    n = len(names)
    values, line_nos = array("d"), array("q")
    for no, line in lines:
        s = line.strip()
        if s.startswith("#"):
            comments.append(s)
        if not s or s.startswith("#"):
            continue
        fields = _split(s, sep)
        if len(fields) != n:
            raise ValueError(f"{path}, line {no}: {len(fields)} fields, the header has {n}")
        try:
            values.extend([float(f) for f in fields])
        except ValueError:
            j = next(j for j, f in enumerate(fields) if not _is_number(f))
            raise ValueError(f"{path}, line {no}, column {names[j]!r}: not a number: "
                             f"{fields[j]!r}") from None
        line_nos.append(no)
    if not line_nos:
        raise ValueError(f"{path}: header but no data rows")
    return (np.frombuffer(values, dtype=float).reshape(-1, n), np.frombuffer(line_nos, dtype=np.int64))


def _check_header(path: Path, no: int, names: list, columns) -> None:
    if all(_is_number(n) for n in names):
        raise ValueError(f"{path}, line {no}: expected a header row of column names, got numbers")
    seen = set()
    for n in names:
        if n in seen or n == "":
            raise ValueError(f"{path}, line {no}: column name {n!r} is empty or repeated")
        seen.add(n)
    for c in columns or ():
        if c not in names:
            raise ValueError(f"{path}: no column {c!r}; available: {', '.join(names)}")


def load_table(path, columns=None) -> dict:
    """Read a whitespace- or comma-separated table with one header row into {column: array}.

    Lines starting with # are comments. Every row must have as many fields as the header and
    every field must be a finite number. The file may be UTF-8 (with or without a BOM) or
    Latin-1, with LF, CRLF or CR line ends, and its names and fields may be in double quotes;
    UTF-16 and binary files are refused. Errors name the file, the line and the column, or the
    missing column and the available ones.

    Parameters
    ----------
    path : str or pathlib.Path
        The file.
    columns : str or sequence of str, optional
        Names that must be present; when given, only those are returned (in that order), else all.

    Returns
    -------
    dict
        {column name: float array (rows,)}.
    """
    if isinstance(columns, str):
        columns = [columns]
    t = _read_table(path, columns=columns)
    wanted = t.names if columns is None else list(columns)
    return {c: t.data[:, t.names.index(c)].copy() for c in wanted}


# --- the rig's identification file ----------------------------------------------------------------
def load_rig_csv(path=RIG_CSV):
    """Load a rig identification CSV (as written by ``sma-lab rig-data``) into a RigRecord.

    Checks the header (names and units, in order), numbers, NaN/inf and strictly increasing
    time; errors are ValueError naming the line and the column. Lengths are returned in m.
    """
    from .plants.rig import RigRecord

    table = _read_table(path, sep=",")
    path, hno, names, comments = table.path, table.header_line, table.names, table.comments
    expected = [c[0] for c in RIG_CSV_COLUMNS]
    if len(names) != len(expected):
        raise ValueError(f"{path}, line {hno}: {len(names)} columns, expected {len(expected)}: "
                         f"{','.join(expected)}")
    for j, (got, (want, unit, _, _)) in enumerate(zip(names, RIG_CSV_COLUMNS, strict=True)):
        if got != want:
            quantity = want.rsplit("_", 1)[0] if want != "stiffness_N_per_m" else "stiffness"
            hint = (f"wrong unit: this column must be in {unit}" if got.startswith(quantity)
                    else f"expected {want!r} [{unit}]")
            raise ValueError(f"{path}, line {hno}, column {j + 1} ({got!r}): {hint}")
    cols = {name: table.data[:, j].copy() for j, name in enumerate(names)}
    t = cols["time_s"]
    bad = np.flatnonzero(np.diff(t) <= 0)
    if bad.size:
        i = int(bad[0]) + 1
        raise ValueError(f"{path}, line {table.line(i)}, column 'time_s': time {t[i]:g} s is not after "
                         f"the previous sample's {t[i - 1]:g} s (time must increase)")
    cur = cols["current_A"]
    if np.any(cur < 0):
        i = int(np.flatnonzero(cur < 0)[0])
        raise ValueError(f"{path}, line {table.line(i)}, column 'current_A': negative current {cur[i]:g} A")
    values = {_RECORD_FIELD.get(name, name): cols[name] / factor for name, _, _, factor in RIG_CSV_COLUMNS}
    return RigRecord(**values, truth=None, meta={"source": str(path), "comments": comments})


def rig_csv_text(record) -> str:
    """The CSV text of a simulated identification record (from rig.identification_experiment):
    comment header, unit-named columns and fixed float formats, so the same record always gives
    the same bytes."""
    from .plants.rig import DEFAULT_RIG

    if not record.meta or "params" not in record.meta:
        raise ValueError("record must come from sma_lab.plants.rig.identification_experiment (meta missing)")
    p, seed, Ts = record.meta["params"], record.meta["seed"], record.meta["Ts"]
    t = p.transformation_temperatures()
    kM, kA = p.k_range
    which = ("sma_lab.plants.rig.RigParams() defaults" if p == DEFAULT_RIG
             else "custom sma_lab.plants.rig.RigParams")
    lines = [
        "# sma-lab virtual rig: identification experiment (paper Section 2.4): the spring rests at",
        f"# ambient, is heated at {record.meta['I']:g} A until the thermocouple reads A_f, then cools "
        "naturally to ambient.",
        f"# seed: {seed}; sampling period: {Ts:g} s; rig: {which} "
        f"(load {p.m_load * 1e3:g} g, k {kM:.1f}-{kA:.1f} N/m,",
        f"#   A_s {t['A_s']:g}, A_f {t['A_f']:g}, M_s {t['M_s']:g}, M_f {t['M_f']:g} degC, "
        f"l_s0 {p.l_s0 * 1e3:g} mm)",
        "# current_A[k] is held from time_s[k] to time_s[k+1]; stiffness = F_l / (length - l_s0), eq. 16.",
        f"# regenerate: sma-lab rig-data --seed {seed} --Ts {Ts:g} "
        "--out sma_lab/data/rig_identification.csv --force",
        RIG_CSV_HEADER,
    ]
    cols = [getattr(record, _RECORD_FIELD.get(name, name)) for name, _, _, _ in RIG_CSV_COLUMNS]
    lines.extend(rig_csv_row(*row) for row in zip(*cols, strict=True))
    return "\n".join(lines) + "\n"


def write_rig_csv(path, seed: int = 0, Ts: float = RIG_DATA_TS, force: bool = False) -> tuple[Path, int]:
    """Run the rig's identification experiment with this seed and write it as CSV.

    Refuses to replace an existing file unless force (FileExistsError); returns (path, rows).
    """
    from .plants.rig import identification_experiment

    path = Path(path)
    if path.exists() and not force:
        raise FileExistsError(f"{path} exists; pass --force to replace it")
    record = identification_experiment(seed=seed, Ts=Ts)
    atomic_write_text(path, rig_csv_text(record), overwrite=force)
    return path, len(record)


# --- writing ------------------------------------------------------------------------------------
_WRITES = [0]  # files written (renamed into place) by this process, for the command line's messages


def writes_completed() -> int:
    """How many files atomic_write_bytes and publish have put in place in this process.

    Returns
    -------
    int
        The count.
    """
    return _WRITES[0]


def _existing_mode(path: Path) -> int | None:
    try:
        return stat.S_IMODE(os.stat(path).st_mode)
    except FileNotFoundError:
        return None


def _temp_beside(path: Path) -> tuple[int, Path]:
    """A new hidden temporary file next to path: (fd, name), created 0666 minus the umask."""
    flags = os.O_WRONLY | os.O_CREAT | os.O_EXCL | getattr(os, "O_CLOEXEC", 0)
    for _ in range(100):
        tmp = path.parent / f".{path.name}.{secrets.token_hex(4)}.tmp"
        try:
            return os.open(tmp, flags, 0o666), tmp
        except FileExistsError:
            continue
    raise FileExistsError(f"{path.parent}: could not create a temporary file")


def atomic_write_bytes(path, data: bytes, overwrite: bool = False, result: bool = True) -> Path:
    """Write bytes to path through a temporary file and an atomic rename.

    A crash mid-write never leaves a half-written file; the temporary file (hidden, next to the
    target) is removed on any failure, and Ctrl-C or SIGTERM arriving during the write take effect
    once it is complete (sma_lab._signals). The file keeps the mode of the one it replaces; a new
    file gets 0666 minus the umask, like any file the user creates.

    Parameters
    ----------
    path : str or pathlib.Path
        The file to write (its folder is created if missing).
    data : bytes
        Its content.
    overwrite : bool
        Replace an existing file (FileExistsError otherwise).
    result : bool
        Count the file among the command's results (writes_completed; default True). False for
        the kit's own cache entries: an interrupted command that only cached an identification has
        still written nothing of the user's.

    Returns
    -------
    pathlib.Path
        The path written.
    """
    from ._signals import deferred_signals

    path = Path(path)
    if path.exists() and not overwrite:
        raise FileExistsError(f"{path} exists; pass overwrite=True to replace it")
    if path.exists() and not path.is_file():  # a rename would replace a device or a folder's entry
        raise ValueError(f"{path}: is not a regular file; refusing to replace it")
    path.parent.mkdir(parents=True, exist_ok=True)
    with deferred_signals():
        fd, tmp = _temp_beside(path)
        try:
            mode = _existing_mode(path)
            if mode is not None:
                os.fchmod(fd, mode)
            with os.fdopen(fd, "wb") as fh:
                fh.write(data)
                fh.flush()
                os.fsync(fh.fileno())
            os.replace(tmp, path)
            _WRITES[0] += 1 if result else 0
        except BaseException:
            try:
                os.unlink(tmp)
            except FileNotFoundError:
                pass
            raise
    return path


def atomic_write_text(path, text: str, overwrite: bool = False) -> Path:
    """Write text to path atomically (UTF-8, '\\n' line ends; atomic_write_bytes for the rules).

    Parameters
    ----------
    path : str or pathlib.Path
        The file to write.
    text : str
        Its content.
    overwrite : bool
        Replace an existing file.

    Returns
    -------
    pathlib.Path
        The path written.
    """
    return atomic_write_bytes(path, text.encode("utf-8"), overwrite)


def publish(src, dst) -> Path:
    """Move a finished file into place atomically (same file system), keeping dst's mode if it exists.

    Parameters
    ----------
    src : str or pathlib.Path
        The finished file (e.g. a figure drawn into a staging folder next to dst).
    dst : str or pathlib.Path
        Its final name.

    Returns
    -------
    pathlib.Path
        dst.
    """
    src, dst = Path(src), Path(dst)
    mode = _existing_mode(dst)
    if mode is not None:
        os.chmod(src, mode)
    os.replace(src, dst)
    _WRITES[0] += 1
    return dst


def _non_finite(obj, where=""):
    """(where, value) of the first NaN or infinity inside a JSON-ready object, else None."""
    if isinstance(obj, float) and not math.isfinite(obj):
        return where or "the value", obj
    if isinstance(obj, dict):
        items = ((f"{where}.{k}" if where else str(k), v) for k, v in obj.items())
    elif isinstance(obj, (list, tuple)):
        items = ((f"{where}[{i}]", v) for i, v in enumerate(obj))
    else:
        return None
    for w, v in items:
        found = _non_finite(v, w)
        if found:
            return found
    return None


def json_text(obj) -> str:
    """Strict JSON text (indent 2, a final newline): NaN and infinity are refused, naming the key.

    The kit's JSON files are written through here (or with json.dumps(allow_nan=False) where a
    file keeps a layout of its own): Python's json writes NaN and Infinity by default, which no
    strict JSON reader accepts.

    Parameters
    ----------
    obj : dict or list
        JSON-ready data (dicts, lists, str, int, float, bool, None).

    Returns
    -------
    str
        The text.
    """
    try:
        return json.dumps(obj, indent=2, allow_nan=False) + "\n"
    except ValueError:
        where, v = _non_finite(obj) or ("a value", "NaN or infinity")
        raise ValueError(f"{where} is {v}: JSON has no NaN or infinity, nothing was written") from None


def read_json(path, what: str = "JSON file"):
    """Parse a JSON file; every failure (missing, folder, unreadable, encoding, syntax) is one
    ValueError naming the file.

    Parameters
    ----------
    path : str or pathlib.Path
        The file.
    what : str
        What the file is, for the messages.

    Returns
    -------
    object
        The parsed JSON.
    """
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"{path}: is a folder, not a {what}")
    try:
        text = path.read_bytes().decode("utf-8-sig")
    except FileNotFoundError:
        raise ValueError(f"{path}: no such file") from None
    except PermissionError:
        raise ValueError(f"{path}: cannot read it (permission denied)") from None
    except OSError as e:
        raise ValueError(f"{path}: cannot read it ({e.strerror or e})") from None
    except UnicodeDecodeError as e:
        raise ValueError(f"{path}: not UTF-8 text (byte {e.start}); a {what} is UTF-8 JSON") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as e:
        raise ValueError(f"{path}: not valid JSON (line {e.lineno}, column {e.colno}): {e.msg}") from None


# --- checking where outputs go, before the work ----------------------------------------------------
def _writable_folder(folder: Path, what: str, target: Path) -> None:
    """The deepest existing ancestor of folder must be a folder that accepts a new file."""
    d = folder
    while not d.exists() and d != d.parent:
        d = d.parent
    if not d.is_dir():
        raise ValueError(f"{what} {target}: {d} is a file, not a folder")
    try:  # a real probe: permissions, ACLs, read-only mounts and root alike
        fd, probe = tempfile.mkstemp(dir=d, prefix=".sma-lab-probe-")
    except OSError as e:
        raise ValueError(f"{what} {target}: cannot write into {d} ({e.strerror or e})") from None
    os.close(fd)
    os.unlink(probe)


def check_output_file(path, what: str = "--json", overwrite: bool = False, inputs=()) -> Path:
    """Check, before any work, that a result can be written to path; ValueError naming it otherwise.

    Refused: an empty name, a folder or another non-regular file (a device such as /dev/null,
    which an atomic rename would replace), a file of ``inputs`` (also through another spelling or a
    link; even with overwrite: the kit never replaces the data it read), an existing file
    without overwrite (FileExistsError), and a folder that is missing under a file or does not
    accept new files.

    Parameters
    ----------
    path : str or pathlib.Path
        The output file.
    what : str
        How the user named it (an option, e.g. '--json'), for the messages.
    overwrite : bool
        An existing file may be replaced (--force).
    inputs : sequence of str or pathlib.Path
        The files the command reads.

    Returns
    -------
    pathlib.Path
        The path.
    """
    if os.fspath(path) == "":
        raise ValueError(f"{what}: the file name is empty")
    path = Path(path)
    if path.is_dir():
        raise ValueError(f"{what} {path}: is a folder; give a file name")
    if path.exists() and not path.is_file():
        raise ValueError(f"{what} {path}: is not a regular file (a device or a pipe); give a file name")
    if path.exists():
        for inp in inputs:
            if Path(inp).exists() and os.path.samefile(path, inp):
                raise ValueError(f"{what} {path} is the input file {inp}; choose another name "
                                 "(the input is never replaced, even with --force)")
        if not overwrite:
            raise FileExistsError(f"{path} exists; pass --force to replace it")
    _writable_folder(path.parent, what, path)
    return path


def check_output_dir(path, what: str = "--out") -> Path:
    """Check, before any work, that path is (or can become) a folder that accepts new files.

    Parameters
    ----------
    path : str or pathlib.Path
        The output folder.
    what : str
        How the user named it, for the messages.

    Returns
    -------
    pathlib.Path
        The path (not created here).
    """
    if os.fspath(path) == "":
        raise ValueError(f"{what}: the folder name is empty")
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise ValueError(f"{what} {path}: is a file, not a folder")
    _writable_folder(path, what, path)
    return path


# --- presets -----------------------------------------------------------------------------------
def save_preset(p: Preset, path, overwrite: bool = False) -> Path:
    """Save a preset as JSON (atomic; refuses to replace an existing file unless overwrite).

    Parameters
    ----------
    p : sma_lab.params.Preset
        The preset.
    path : str or pathlib.Path
        The JSON file.
    overwrite : bool
        Replace an existing file.

    Returns
    -------
    pathlib.Path
        The path written.
    """
    return atomic_write_text(path, json_text(preset_to_dict(p)), overwrite)


def load_preset(path) -> Preset:
    """Load a preset saved by save_preset; errors name the missing or unknown key.

    Parameters
    ----------
    path : str or pathlib.Path
        The JSON file.

    Returns
    -------
    sma_lab.params.Preset
        The preset (validated).
    """
    path = Path(path)
    d = read_json(path, "preset")
    try:
        return preset_from_dict(d)
    except ValueError as e:
        raise ValueError(f"{path}: {e}") from None


# --- the real NiTi Flexinol data -----------------------------------------------------------------
FLEXINOL_STRESSES_MPA = (50, 100, 150, 172, 200)


def load_flexinol(stress_MPa: int) -> dict:
    """One NiTi Flexinol isobaric cycle (sma_lab/data/niti-flexinol).

    Parameters
    ----------
    stress_MPa : int
        One of FLEXINOL_STRESSES_MPA.

    Returns
    -------
    dict
        T [degC], strain [-], and the recovered strain max(strain) - strain [-] that rises on
        heating like the paper's stiffness.
    """
    if stress_MPa not in FLEXINOL_STRESSES_MPA:
        raise ValueError(f"stress_MPa must be one of {FLEXINOL_STRESSES_MPA}, got {stress_MPa!r}")
    path = DATA_DIR / "niti-flexinol" / f"filtered_data_{stress_MPa}MPa.txt"
    t = load_table(path, ["Temperature", "Strain"])
    return {"T": t["Temperature"], "strain": t["Strain"], "recovered": t["Strain"].max() - t["Strain"]}
