"""The one output rule: every file and folder lfsim writes goes through here.

* Nothing is deleted or replaced without ``force``; ``force`` replaces only what lfsim itself
  would write there: a regular file of the same kind (EXR, npz, PNG, JSON, text), or a folder
  lfsim wrote, recognised by its manifest (a capture's ``capture.json``, a rig's ``rig.json``,
  ...) *and* by the stamp file :data:`STAMP` that only lfsim writes into its folders (a rig
  folder recorded by hardware has a ``rig.json`` but no stamp, so it is never replaced).
  Never an arbitrary folder, a symbolic link, the working directory, one of its parents, or
  the home folder; never a single file of a capture or rig folder (those are written whole),
  nor a study's or the demo's manifest (only their own writer re-writes it).
* No output lies inside (or replaces) one of the command's inputs.  No new output lies inside a
  capture folder (written whole), nor inside a rig folder unless it is an image or light field
  its rig.json can name (:func:`_not_in_data_folder`); a folder output never replaces, and
  files are never written into, an lfsim folder of another kind (a rig folder where a capture
  folder is written, a capture or study folder as ``rig training``'s output).
* Writes go to a temporary sibling ``.tmp-lfsim-<pid>-<nonce>-<seal>-<name>`` (same suffix as
  the output, so numpy appends nothing), created with ``O_EXCL | O_NOFOLLOW`` (a planted
  symbolic link is never followed), then renamed into place; without ``force`` the rename
  never replaces (``link`` for files, ``rename`` onto a non-empty folder fails), so concurrent
  writers cannot clobber each other.  On any failure the temporary is removed.
* A temporary left by a killed run is removed by the next write beside it only when lfsim can
  prove it made it: its pid is dead *and* its ``seal`` is the HMAC, under a private key kept in
  the cache folder (:data:`KEY`, mode 0600), of its pid, nonce and name.  A user's file that
  merely looks like a temporary is never touched; without a usable key nothing is swept (a
  stale temporary is harmless, a deleted file is not).  Output names in the temporary
  namespace (starting with :data:`PREFIX`) are refused.
* Files are created ``0666`` and folders ``0777`` minus the umask, like any other tool.

:func:`plain_name` validates names taken from input files before they become file names.
"""

from __future__ import annotations

import errno
import hashlib
import hmac
import os
import re
import secrets
import shutil
import stat
import warnings
import zipfile

from ._paths import cache_root
from .errors import LfsimError

PREFIX = ".tmp-lfsim-"
#: the file lfsim writes into every folder it creates as an output (its claim to replace it)
STAMP = ".lfsim-folder"
#: the private key that seals lfsim's temporaries, in the cache folder
KEY = "temporaries.key"
_TMP = re.compile(r"^\.tmp-lfsim-(\d+)-([0-9a-f]{8})-([0-9a-f]{16})-((old-)?(.*))$")
_MAGIC = {"exr": (b"\x76\x2f\x31\x01",), "npz": (b"PK\x03\x04", b"PK\x05\x06"), "png": (b"\x89PNG\r\n\x1a\n",)}
_PLAIN = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.+-]*$")


# -- names -------------------------------------------------------------------------------
def plain_name(name, what: str) -> str:
    """``name`` if it can be used as a file name as is (no separators, no ``..``, not hidden)."""
    if not isinstance(name, str) or not _PLAIN.match(name) or len(name) > 128 or ".." in name:
        raise LfsimError(f"{what}: {str(name)[:60]!r} is not a plain name (letters, digits, '_', '-', '.', '+'; "
                         f"no '/', no '..', not starting with '.')")
    return name


# -- temporaries -------------------------------------------------------------------------
def _pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OverflowError):
        return True
    return True


def _stamped(folder: str) -> bool:
    """Does ``folder`` (a real folder, not a link) hold lfsim's stamp file?"""
    s = os.path.join(folder, STAMP)
    return os.path.isdir(folder) and not os.path.islink(folder) and os.path.isfile(s) and not os.path.islink(s)


def _stamp(folder: str, marker: str, contents=None) -> None:
    """Write the stamp; ``contents`` (relative paths) records every file lfsim put in the folder."""
    with open(os.path.join(folder, STAMP), "w") as f:
        f.write(f"written by lfsim; manifest {marker}\n")
        for rel in contents or ():
            f.write(f"file {rel}\n")


def _files_in(folder: str) -> set[str]:
    """Every entry below ``folder`` but the stamp, as relative paths (links and folders included)."""
    out = set()
    for d, dirs, files in os.walk(folder):
        for n in dirs + files:
            rel = os.path.relpath(os.path.join(d, n), folder)
            if rel != STAMP:
                out.add(rel)
    return out


#: the largest stamp lfsim reads: its own record one entry a line (~40 bytes), and its largest
#: folders, rig folders, hold one entry per frame (a 5x5-view rig of 4 shots ~200 entries, 7 KB;
#: a 16x16-view rig of 64 shots ~17 000, 700 KB); a larger stamp is not lfsim's
MAX_STAMP = 4 * 2**20


#: a recorded path lfsim never writes: empty, absolute, not normal (``a//b``, ``./a``, ``a/``), with
#: ``.`` or ``..`` in it, a NUL, or the stamp itself
_BAD_RECORD = re.compile(r"^file (?:|/.*|.*//.*|(?:.*/)?\.\.?(?:/.*)?|.*/|.*\x00.*|" + re.escape(STAMP) + ")$",
                         re.MULTILINE)
_STAMPS: dict = {}   # (stamp file identity, size, times) -> _stamp_record's answer (a folder is checked often)


def _stamp_record(folder: str) -> tuple[list[str] | None, str]:
    """The files ``folder``'s stamp records lfsim wrote, or None and why the stamp cannot be
    lfsim's: larger than :data:`MAX_STAMP`, not UTF-8 text, or recording a path that is not a plain
    relative path inside the folder (absolute, with ``..``, through a link that leaves it, or the
    stamp itself).  lfsim writes none such, so such a stamp is forged or damaged and the folder is
    not taken for lfsim's."""
    try:
        with open(os.path.join(folder, STAMP), "rb") as f:
            st = os.fstat(f.fileno())
            key = (os.path.realpath(folder), st.st_dev, st.st_ino, st.st_size, st.st_mtime_ns, st.st_ctime_ns)
            if key in _STAMPS:
                return _STAMPS[key]
            raw = f.read(MAX_STAMP + 1)
    except OSError:
        return [], ""
    _STAMPS.clear()
    _STAMPS[key] = _judge_stamp(folder, raw)
    return _STAMPS[key]


def _judge_stamp(folder: str, raw: bytes) -> tuple[list[str] | None, str]:
    if len(raw) > MAX_STAMP:
        return None, f"is larger than the {MAX_STAMP // 2**20} MiB lfsim's own stamps stay within"
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError:
        return None, "is not UTF-8 text, which lfsim always writes"
    outside = "records paths outside the folder, which lfsim never writes"
    if _BAD_RECORD.search(text):
        return None, outside
    recorded = [ln[5:] for ln in text.split("\n") if ln.startswith("file ")]
    root = os.path.realpath(folder)
    for d in {rel.rpartition("/")[0] for rel in recorded}:   # each folder resolved once: no link leaves it
        parent = os.path.realpath(os.path.join(folder, d))
        if parent != root and not parent.startswith(root + os.sep):
            return None, outside
    return recorded, ""


def _recorded(folder: str) -> list[str] | None:
    """The files ``folder``'s stamp records lfsim wrote, or None when the stamp cannot be lfsim's
    (:func:`_stamp_record` says why)."""
    return _stamp_record(folder)[0]


def _foreign(folder: str) -> list[str]:
    """What ``folder`` holds beyond the files its stamp records lfsim wrote (everything, when the
    stamp records none, or records a path outside the folder): the user's additions, which a
    replacement must never delete."""
    listed = _recorded(folder)
    if listed is None:
        return sorted(_files_in(folder)) or [STAMP]
    recorded = set(listed)
    parents = {os.path.dirname(r) for r in recorded}
    while "" in parents:
        parents.discard("")
    for r in list(parents):   # the folders holding recorded files count as recorded
        while r:
            recorded.add(r)
            r = os.path.dirname(r)
    return sorted(_files_in(folder) - recorded)


def _ours(folder: str) -> bool:
    """A folder lfsim wrote whole and nobody added to: it may be removed after a replacement."""
    return _stamped(folder) and not _foreign(folder)


def _remove_recorded(folder: str) -> bool:
    """Remove an output folder lfsim replaced by deleting exactly the files its stamp records,
    then the emptied folders bottom-up with ``rmdir`` -- which fails on anything else, so a file
    the user added (even after the last check) is never deleted.  True when the folder is gone."""
    recorded = _recorded(folder)
    if recorded is None or not _ours(folder):
        return False
    dirs = {folder}
    for rel in recorded:
        p = os.path.join(folder, rel)
        try:
            if stat.S_ISDIR(os.lstat(p).st_mode):
                dirs.add(p)
            else:
                os.unlink(p)
        except OSError:
            pass
    try:
        os.unlink(os.path.join(folder, STAMP))
    except OSError:
        pass
    for d in sorted(dirs, key=len, reverse=True):   # deepest first; a non-empty one stays
        try:
            os.rmdir(d)
        except OSError:
            pass
    return not os.path.lexists(folder)


def _remove(path: str, set_aside: bool = False) -> None:
    """Remove a temporary of a dead run: a file or link, or a folder lfsim stamped (never another
    folder; ``rmtree`` never follows links inside it).  A folder set aside by a replacement
    (``set_aside``) was an output the user could see: only what lfsim recorded writing in it is
    removed (:func:`_remove_recorded`)."""
    st = os.lstat(path)
    if stat.S_ISDIR(st.st_mode):
        if set_aside:
            _remove_recorded(path)
        elif _stamped(path):   # a sealed temporary the user never saw, half-filled by a killed run
            shutil.rmtree(path, ignore_errors=True)
    else:
        os.unlink(path)


def sweep(directory: str) -> list[str]:
    """Remove the temporaries that killed runs left in ``directory`` (their pid is dead); a
    folder set aside by an interrupted ``force`` replacement goes back when nothing replaced it."""
    done = []
    try:
        names = os.listdir(directory)
    except OSError:
        return done
    key = _key()
    if key is None:
        return done
    for n in names:
        m = _TMP.match(n)
        if not m or not hmac.compare_digest(m.group(3), _seal(key, int(m.group(1)), m.group(2), m.group(4))) \
                or _pid_alive(int(m.group(1))):
            continue
        p = os.path.join(directory, n)
        aside, name = bool(m.group(5)), m.group(6)
        try:
            if aside and name and not os.path.lexists(os.path.join(directory, name)):
                os.rename(p, os.path.join(directory, name))
            else:
                _remove(p, set_aside=aside)
            done.append(n)
        except OSError:
            pass
    return done


_KEYS: dict = {}


def _key() -> bytes | None:
    """The private key sealing this user's temporaries (made once, atomically, mode 0600); None
    when the cache folder cannot hold it (then temporaries carry a random seal and are never swept)."""
    root = cache_root()
    if root is None:
        return None
    path = os.path.join(str(root), KEY)
    if path in _KEYS:
        return _KEYS[path]
    key = None
    try:
        if not os.path.lexists(path):
            tmp = f"{path}.{os.getpid()}-{secrets.token_hex(4)}"
            fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW, 0o600)
            try:
                os.write(fd, secrets.token_bytes(32))
            finally:
                os.close(fd)
            try:
                os.link(tmp, path)     # never replaces a key another process made meanwhile
            except FileExistsError:
                pass
            finally:
                os.unlink(tmp)
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW)
        try:
            st = os.fstat(fd)
            if stat.S_ISREG(st.st_mode) and not st.st_mode & 0o077:
                key = os.read(fd, 33)
        finally:
            os.close(fd)
    except OSError:
        key = None
    key = key if key is not None and len(key) == 32 else None
    _KEYS[path] = key
    return key


def _seal(key: bytes | None, pid: int, nonce: str, name: str) -> str:
    if key is None:
        return secrets.token_hex(8)
    return hmac.new(key, f"{pid}-{nonce}-{name}".encode("utf-8", "surrogateescape"), hashlib.sha256).hexdigest()[:16]


def _tmp_path(dest: str, tag: str = "", pid: int | None = None) -> str:
    """A sealed temporary beside ``dest`` (``tag`` ``"old-"`` for a folder set aside)."""
    base = os.path.basename(dest)
    if len(base) > 120:
        base = base[-120:]
    pid = os.getpid() if pid is None else pid
    nonce = secrets.token_hex(4)
    name = f"{tag}{base}"
    return os.path.join(os.path.dirname(dest), f"{PREFIX}{pid}-{nonce}-{_seal(_key(), pid, nonce, name)}-{name}")


# -- the checks --------------------------------------------------------------------------
def _not_temporary(dest: str) -> None:
    if os.path.basename(dest).startswith(PREFIX):
        raise LfsimError(f"{dest}: names starting with {PREFIX!r} are lfsim's temporaries; choose another name")


def _real(p: str) -> str:
    return os.path.realpath(os.path.abspath(p))


def _within(p: str, root: str) -> bool:
    try:
        return os.path.commonpath([p, root]) == root
    except ValueError:
        return False


def _protected(real: str) -> bool:
    """The working directory, a parent of it, the home folder or the file system root."""
    cwd = _real(os.getcwd())
    home = _real(os.path.expanduser("~"))
    return real in (home, os.path.sep) or _within(cwd, real)


def _sniff(path: str, kind: str | None) -> bool:
    """Does the existing regular file at ``path`` look like what lfsim writes as ``kind``?"""
    if kind is None:
        return True
    try:
        with open(path, "rb") as f:
            head = f.read(4096)
    except OSError:
        return False
    if not head:
        return True  # an empty file holds nothing to lose
    if kind in _MAGIC:
        return head.startswith(_MAGIC[kind])
    if kind == "json":
        return head.lstrip()[:1] in (b"{", b"[")
    return b"\0" not in head  # text


#: the manifests of data folders (a capture, a rig recording): written only as whole folders,
#: so no file inside one is ever replaced by a single-file output
DATA_MANIFESTS = ("capture.json", "rig.json")
#: the manifests of workspaces (a study's, the demo's): replaced only by their own writer
WORKSPACE_MANIFESTS = ("study.json", "report.json")


#: what each manifest makes a folder, in messages
_KINDS = {"capture.json": "capture folder", "rig.json": "rig folder", "study.json": "study folder",
          "report.json": "demo folder"}


def _data_folder(path: str) -> str | None:
    """The manifest of the capture or rig folder that ``path`` lies in (any level up: a rig's
    frames are nested), if any (:func:`_not_in_data_folder` says what may be added to one)."""
    d = os.path.dirname(path)
    while True:
        for m in DATA_MANIFESTS:
            if os.path.isfile(os.path.join(d, m)):
                return os.path.join(d, m)
        up = os.path.dirname(d)
        if up == d:
            return None
        d = up


def manifest_kind(name: str) -> str | None:
    """What a folder holding the manifest ``name`` (``"capture.json"``) is, in messages
    (``"capture folder"``); None for a name that is no lfsim manifest."""
    return _KINDS.get(name)


def lfsim_folder(folder: str) -> str | None:
    """The manifest of the lfsim folder ``folder`` is (a capture's, a rig's, a study's, the
    demo's), if any."""
    return _other_kind(folder, None) if os.path.isdir(folder) else None


def _other_kind(dest: str, folder: str | None) -> str | None:
    """The manifest of another kind of lfsim folder than ``folder`` that the existing folder
    ``dest`` holds (a rig folder where a capture folder is written, a capture folder where a
    folder of files is made), if any."""
    for m in DATA_MANIFESTS + WORKSPACE_MANIFESTS:
        if m != folder and os.path.isfile(os.path.join(dest, m)):
            return m
    return None


#: what a new file inside a rig folder may be: the images and light fields its rig.json can name
#: (frames, patterns, training and truth light fields; FORMAT.md), written there to be named
RIG_CONTENT = ("exr", "png")


def _not_in_data_folder(dest: str, folder: bool, kind: str | None) -> None:
    """The output rule for lfsim's data folders (:data:`DATA_MANIFESTS`): a new output lies
    inside one only as what its manifest can name.  A capture folder is its shots, operator and
    manifest, written whole: nothing is added to it.  A rig folder may gain the images and light
    fields its rig.json names (:data:`RIG_CONTENT`), never a folder output (a capture, a rig, a
    folder of training files) nor another kind of file (a calibration, a dictionary, a report)."""
    owner = _data_folder(dest)
    if owner is None:
        return
    m = os.path.basename(owner)
    if m == "rig.json" and not folder and kind in RIG_CONTENT:
        return
    why = ("lfsim writes a capture folder whole and adds nothing to it" if m == "capture.json" else
           "a rig folder holds only the frames, patterns and light fields its rig.json names")
    raise LfsimError(f"{dest}: lies inside the {_KINDS[m]} {os.path.dirname(owner)} (it holds {m}); {why}: write "
                     f"the {'output folder' if folder else 'output'} elsewhere")


def _what(kind: str | None) -> str:
    return {"exr": "an EXR file", "npz": "an npz file", "png": "a PNG file", "json": "a JSON file"}.get(kind, "a text file")


def check(dest, *, force: bool = False, inputs=(), folder: str | None = None, kind: str | None = None,
          reuse: bool = False, own=(), manifest: bool = False, content: str | None = None) -> str:
    """Refuse ``dest`` unless writing it obeys the output rule; return it as an absolute path.

    ``folder`` is the manifest file name that marks a folder output (``"capture.json"``);
    ``kind`` the type of a file output (whose path must not end in a separator: that names a
    folder).  ``reuse`` accepts an existing folder with the manifest without ``force`` (a command
    whose folder is its own workspace: the demo, a study); a folder
    holding nothing but the names in ``own`` (and temporaries) counts as written by lfsim too.
    A file output never replaces a file of a capture or rig folder (:data:`DATA_MANIFESTS`), nor
    a workspace's manifest (:data:`WORKSPACE_MANIFESTS`) unless ``manifest`` (its own writer);
    ``content``, for an npz, is which of lfsim's npz files is written (:func:`npz_content`): an
    existing one of another content is never replaced (a mask never replaces a dictionary), and
    this is known before the work that makes the output, so commands check it first.
    """
    if dest is None or os.fspath(dest) == "":
        raise LfsimError("empty output path")
    raw = os.fspath(dest)
    if not folder and (raw.endswith(os.sep) or raw.endswith(os.sep + ".")):
        raise LfsimError(f"{raw}: a trailing {os.sep!r} names a folder, but {_what(kind) if kind else 'a file'} is "
                         f"written here; drop the trailing {os.sep!r}")
    try:
        os.getcwd()
    except FileNotFoundError:
        raise LfsimError("the working directory no longer exists; change to an existing folder") from None
    dest = os.path.abspath(raw)
    _not_temporary(dest)
    real = _real(dest)
    if _protected(real):
        raise LfsimError(f"{dest}: is the working directory, one of its parents or the home folder; "
                         f"choose a new output path")
    for inp in inputs or ():
        if inp is None:
            continue
        ri = _real(os.fspath(inp))
        if real == ri or (os.path.isdir(ri) and _within(real, ri)):
            raise LfsimError(f"{dest}: lies inside the input {os.fspath(inp)}; write the output elsewhere")
        if folder and _within(ri, real):
            raise LfsimError(f"{dest}: would replace the folder holding the input {os.fspath(inp)}")
    if not (os.path.isfile(dest) and not os.path.islink(dest)):  # an existing file: the replacement rule below
        _not_in_data_folder(dest, bool(folder), kind)
    try:
        st = os.lstat(dest)
    except FileNotFoundError:
        return _suffixed(dest, kind)
    except OSError as e:
        raise LfsimError(f"{dest}: cannot be written ({e.strerror})") from None
    if stat.S_ISLNK(st.st_mode):
        raise LfsimError(f"{dest}: is a symbolic link; not replacing it (remove it or choose another path)")
    if folder:
        if not stat.S_ISDIR(st.st_mode):
            raise LfsimError(f"{dest}: exists and is not a folder; not replacing it")
        try:
            empty = not os.listdir(dest)
        except OSError as e:
            raise LfsimError(f"{dest}: cannot be read ({e.strerror})") from None
        if empty:
            return _writable(dest)
        ours = _stamped(dest) and os.path.isfile(os.path.join(dest, folder)) \
            and not os.path.islink(os.path.join(dest, folder))
        if not ours and own:  # a stamped folder its writer left before its manifest (interrupted): only its names
            ours = _stamped(dest) and all(n in own or n.startswith(PREFIX) or n == STAMP for n in os.listdir(dest))
        if ours and reuse:   # a workspace, re-written in place: nothing in it is removed
            return _writable(dest)
        if ours and force:
            extra = _foreign(dest)
            recorded, why = _stamp_record(dest)
            if extra and recorded is None:
                raise LfsimError(f"{dest}: its {STAMP} {why} (a forged or damaged stamp): not a folder lfsim "
                                 "wrote; not replacing it even with --force")
            if extra:
                raise LfsimError(f"{dest}: holds files lfsim did not write ({extra[0]}"
                                 f"{' ...' if len(extra) > 1 else ''}); not replacing it even with --force")
            return _writable(dest)
        other = _other_kind(dest, folder)
        if not ours and other:
            raise LfsimError(f"{dest}: is {'an lfsim' if _stamped(dest) else 'a'} {_KINDS[other]} (it holds {other}), "
                             f"not a {_KINDS.get(folder, 'folder')} (no {folder}); an output replaces only a folder of "
                             "its own kind: not replacing it" + (" even with --force" if force else ""))
        if not ours:
            raise LfsimError(f"{dest}: exists and is not a folder lfsim wrote (no {folder} with lfsim's {STAMP}); "
                             "not replacing it" + (" even with --force" if force else ""))
        raise LfsimError(f"{dest}: exists; not replacing it (pass --force to replace it)")
    if stat.S_ISDIR(st.st_mode):
        raise LfsimError(f"{dest}: is a folder; the output must be a file")
    if not stat.S_ISREG(st.st_mode):
        raise LfsimError(f"{dest}: exists and is not a regular file; not replacing it")
    if not force:
        raise LfsimError(f"{dest}: exists; not replacing it (pass --force to replace it)")
    owner = _data_folder(dest)
    if owner is not None:
        raise LfsimError(f"{dest}: belongs to the {_KINDS[os.path.basename(owner)]} {os.path.dirname(owner)}; "
                         "not replacing it even with --force (write the output elsewhere)")
    if os.path.basename(dest) in WORKSPACE_MANIFESTS and _stamped(os.path.dirname(dest)) and not manifest:
        raise LfsimError(f"{dest}: is the manifest of the lfsim folder {os.path.dirname(dest)}; not replacing it "
                         "even with --force (write the output elsewhere)")
    if not _sniff(dest, kind):
        raise LfsimError(f"{dest}: exists and is not {_what(kind)} lfsim would write; not replacing it even with --force")
    if kind == "npz" and content:
        try:
            with zipfile.ZipFile(dest) as z:
                theirs = npz_content(z.namelist())
        except (zipfile.BadZipFile, OSError, ValueError):
            theirs = None
        if theirs and theirs != content:
            raise LfsimError(f"{dest}: holds an lfsim {theirs} file, not a {content}; not replacing it even with --force")
    return _suffixed(dest, kind)


#: the suffix a file output of each kind must have (what is written is what the name says)
SUFFIXES = {"exr": ".exr", "npz": ".npz", "png": ".png", "json": ".json"}


def _suffixed(dest: str, kind: str | None) -> str:
    suffix = SUFFIXES.get(kind or "")
    if suffix and not dest.lower().endswith(suffix):
        raise LfsimError(f"{dest}: {_what(kind)} is written here, so the name must end in {suffix}")
    return _writable(dest)


def _writable(dest: str) -> str:
    """Refuse now, before any work, an output whose folder (or nearest existing ancestor) cannot
    be written: no permission, or a read-only file system."""
    d = os.path.dirname(dest)
    while d and not os.path.lexists(d):
        d = os.path.dirname(d) if os.path.dirname(d) != d else ""
    if d and not (os.path.isdir(d) and os.access(d, os.W_OK | os.X_OK)):
        why = "not a folder" if not os.path.isdir(d) else (
            "read-only file system" if _read_only_fs(d) else "permission denied")
        raise LfsimError(f"{d}: cannot write here ({why})")
    return dest


def _read_only_fs(d: str) -> bool:
    try:
        return bool(os.statvfs(d).f_flag & getattr(os, "ST_RDONLY", 1))
    except (OSError, AttributeError):
        return False


# -- files -------------------------------------------------------------------------------
def _prepare(dest: str) -> str:
    """The checked output's folder made, dead runs' temporaries there removed; the temporary's path."""
    d = os.path.dirname(dest)
    try:
        os.makedirs(d, exist_ok=True)
    except OSError as e:
        raise LfsimError(f"{d}: cannot create the output folder ({e.strerror})") from None
    sweep(d)
    return _tmp_path(dest)


def _create(tmp: str) -> int:
    return os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | getattr(os, "O_CLOEXEC", 0), 0o666)


def _commit_file(tmp: str, dest: str, force: bool) -> None:
    if force:
        os.replace(tmp, dest)
        return
    try:
        os.link(tmp, dest)       # never replaces: fails if dest appeared meanwhile
    except FileExistsError:
        raise LfsimError(f"{dest}: exists; not replacing it (pass --force to replace it)") from None
    except OSError as e:
        if e.errno not in (errno.EPERM, errno.ENOTSUP, errno.EOPNOTSUPP, errno.EXDEV, errno.EMLINK):
            raise
        if os.path.lexists(dest):  # a file system without hard links
            raise LfsimError(f"{dest}: exists; not replacing it (pass --force to replace it)") from None
        os.rename(tmp, dest)
        return
    os.unlink(tmp)


def write_file(dest, write, *, force: bool = False, inputs=(), kind: str | None = None, fileobj: bool = False,
               text: bool = False, manifest: bool = False, content: str | None = None) -> str:
    """Write one file atomically under the output rule.

    ``write(tmp_path)`` (a path with the final suffix) or, with ``fileobj``, ``write(f)`` on an
    open file (binary, or text with ``text``); ``manifest``: the file is its folder's own manifest
    (:func:`check`), ``content`` which npz it is (:func:`check`).  Returns the absolute path written.
    """
    dest = check(dest, force=force, inputs=inputs, kind=kind, manifest=manifest, content=content)
    d = os.path.dirname(dest)
    tmp = _prepare(dest)
    try:
        fd = _create(tmp)
    except OSError as e:
        raise LfsimError(f"{d}: cannot write here ({e.strerror})") from None
    try:
        ino = os.fstat(fd).st_ino
        if fileobj:
            with os.fdopen(fd, "w" if text else "wb", **({"encoding": "utf-8", "newline": ""} if text else {})) as f:
                write(f)
        else:
            os.close(fd)
            write(tmp)
        st = os.lstat(tmp)
        if not stat.S_ISREG(st.st_mode):
            raise LfsimError(f"{tmp}: replaced by something else while writing")
        if st.st_ino != ino:   # the writer re-created the file: give it the usual mode
            os.chmod(tmp, 0o666 & ~_umask())
        _commit_file(tmp, dest, force)
    except BaseException as e:
        try:
            if os.path.lexists(tmp):
                os.unlink(tmp)
        except OSError:
            pass
        if isinstance(e, OSError):   # a full disk, a read-only file system, a vanished folder
            raise LfsimError(f"{dest}: could not be written ({e.strerror or e}); nothing was replaced") from None
        raise
    return dest


def _umask() -> int:
    m = os.umask(0o22)
    os.umask(m)
    return m


def write_text(dest, text: str, **kw) -> str:
    return write_file(dest, lambda f: f.write(text), fileobj=True, text=True, **{"kind": "text", **kw})


def _finite(o, default=None):
    """``o`` with every non-finite number replaced by null (JSON has no Infinity or NaN)."""
    if isinstance(o, dict):
        return {k: _finite(v, default) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_finite(v, default) for v in o]
    if isinstance(o, float) or type(o).__name__.startswith("float"):
        try:
            f = float(o)
        except (TypeError, ValueError):
            return o
        return f if f == f and f not in (float("inf"), float("-inf")) else None
    return o


def write_json(dest, obj, *, indent=2, default=None, **kw) -> str:
    """Strict JSON (non-finite numbers written as null)."""
    import json

    def dump(f):
        json.dump(_finite(obj), f, indent=indent, default=(lambda o: _finite(default(o))) if default else None,
                  allow_nan=False)

    return write_file(dest, dump, fileobj=True, text=True, **{"kind": "json", **kw})


def npz_content(names) -> str | None:
    """Which of lfsim's npz files members ``names`` make (None: not one lfsim writes)."""
    n = {str(x)[:-4] if str(x).endswith(".npy") else str(x) for x in names}
    if {"atoms", "header"} <= n:
        return "dictionary"
    if "meta" in n and ("tile" in n or "tiles" in n or "aperture_codes" in n):
        return "mask"
    if "meta" in n and any(x.startswith("w__") for x in n):
        return "calibration"
    return None


def write_npz(dest, arrays: dict, *, compressed: bool = True, **kw) -> str:
    """``np.savez[_compressed]`` through an open file (numpy appends no suffix).  With ``force``
    an existing npz is replaced only by one of the same content (:func:`npz_content`, checked by
    :func:`check`): a mask never replaces a dictionary, a calibration never a mask."""
    import numpy as np

    save = np.savez_compressed if compressed else np.savez
    return write_file(dest, lambda f: save(f, **arrays), fileobj=True,
                      **{"kind": "npz", "content": npz_content(arrays), **kw})


# -- folders -----------------------------------------------------------------------------
def write_folder(dest, fill, *, marker: str, force: bool = False, inputs=(), reuse: bool = False) -> str:
    """Write a folder atomically: ``fill(tmp_folder)`` writes its files (``marker`` among them),
    then the folder is renamed into place.  An existing folder is replaced only with ``force``
    and only when it holds ``marker`` (lfsim wrote it); the old one is removed after the swap."""
    dest = check(dest, force=force, inputs=inputs, folder=marker, reuse=reuse)
    parent = os.path.dirname(dest)
    tmp = _prepare(dest)
    try:
        os.mkdir(tmp, 0o777)
    except OSError as e:
        raise LfsimError(f"{parent}: cannot write here ({e.strerror})") from None
    try:
        _stamp(tmp, marker)
        fill(tmp)
        if not os.path.isfile(os.path.join(tmp, marker)):
            raise LfsimError(f"{dest}: internal error, the folder written has no {marker}")
        _stamp(tmp, marker, sorted(_files_in(tmp)))
        _commit_folder(tmp, dest, marker, force or reuse)
    except BaseException as e:
        shutil.rmtree(tmp, ignore_errors=True)
        if isinstance(e, OSError):
            raise LfsimError(f"{dest}: could not be written ({e.strerror or e}); nothing was replaced") from None
        if isinstance(e, LfsimError) and tmp in str(e):   # name the folder the user asked for
            raise LfsimError(str(e).replace(tmp, dest)) from None
        raise
    return dest


def _commit_folder(tmp: str, dest: str, marker: str, replace: bool) -> None:
    for _ in range(20):
        try:
            os.rename(tmp, dest)   # succeeds when dest is absent or an empty folder
            return
        except OSError as e:
            if e.errno not in (errno.ENOTEMPTY, errno.EEXIST, errno.ENOTDIR, errno.EISDIR):
                raise
        # dest is there and not empty (maybe it appeared while we wrote)
        check(dest, force=replace, folder=marker)
        old = _tmp_path(dest, "old-")
        moved = False
        try:
            os.rename(dest, old)
            moved = True
            os.rename(tmp, dest)
        except BaseException as e:  # the new folder did not go in: the old one goes back at once
            if moved:
                try:
                    os.rename(old, dest)
                except OSError:
                    pass
            if not isinstance(e, OSError):
                raise
            continue               # another writer moved or took it; try again
        if not _remove_recorded(old):  # only what lfsim recorded goes; anything added stays, kept beside
            warnings.warn(f"{dest}: the folder replaced had gained files meanwhile; it is kept as {old}",
                          RuntimeWarning, stacklevel=3)
        return
    raise LfsimError(f"{dest}: other processes keep writing it; not replacing it")


def claim_folder(dest, marker: str) -> str:
    """Create ``dest`` (already :func:`check`-ed) as a workspace folder lfsim may re-write in
    place later (the demo's, a study's): it gets the stamp."""
    dest = os.path.abspath(os.fspath(dest))
    made = False
    try:
        if not os.path.isdir(dest):
            os.makedirs(os.path.dirname(dest), exist_ok=True)
            os.mkdir(dest)      # fails if it appeared meanwhile: then it is not ours to clean up
            made = True
        if not _stamped(dest):
            _stamp(dest, marker)
    except OSError as e:
        if made:   # a folder this call made (a full disk): take back the stamp and the empty folder only
            for undo in (os.unlink, os.rmdir):
                try:
                    undo(os.path.join(dest, STAMP) if undo is os.unlink else dest)
                except OSError:
                    pass
        raise LfsimError(f"{dest}: cannot create the output folder ({e.strerror})") from None
    return dest


def make_folder(dest, *, force: bool = False, inputs=(), own=()) -> str:
    """Create (or accept an existing) folder to put outputs in one by one (``rig training``):
    the files themselves follow the output rule.  An existing folder is accepted when it is
    empty, when lfsim made it (its stamp), or when it holds nothing but the names in ``own``
    (what the command writes); a user's folder with other files in it is refused."""
    dest = os.path.abspath(os.fspath(dest))
    _not_temporary(dest)
    real = _real(dest)
    if os.path.lexists(dest) and os.path.islink(dest):
        raise LfsimError(f"{dest}: is a symbolic link; choose a real folder")
    for inp in inputs or ():
        if inp is None:
            continue
        ri = _real(os.fspath(inp))
        if real == ri or (os.path.isdir(ri) and _within(real, ri)):
            raise LfsimError(f"{dest}: lies inside the input {os.fspath(inp)}; write the output elsewhere")
    _not_in_data_folder(dest, True, None)
    if os.path.exists(dest) and not os.path.isdir(dest):
        raise LfsimError(f"{dest}: exists and is not a folder")
    other = _other_kind(dest, None) if os.path.isdir(dest) else None
    if other:
        raise LfsimError(f"{dest}: is {'an lfsim' if _stamped(dest) else 'a'} {_KINDS[other]} (it holds {other}); "
                         "files are written only into a folder of their own: choose a new or empty folder")
    if os.path.isdir(dest) and not _stamped(dest):
        other = [n for n in os.listdir(dest) if n not in own and not n.startswith(PREFIX)]
        if other:
            raise LfsimError(f"{dest}: exists and holds files lfsim did not write ({other[0]}"
                             f"{' ...' if len(other) > 1 else ''}); choose a new or empty folder")
    _writable(os.path.join(dest, "x"))
    try:
        new = not os.path.isdir(dest)
        os.makedirs(dest, exist_ok=True)
        if new or not os.listdir(dest):
            _stamp(dest, "")
    except OSError as e:
        raise LfsimError(f"{dest}: cannot create the output folder ({e.strerror})") from None
    return dest
