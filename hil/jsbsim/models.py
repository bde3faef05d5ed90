"""Finding a JSBSim model and loading it with no socket and no output file.

A model is named (``c172p``: looked up in the ``jsbsim`` package's own
``aircraft/`` folder) or given as a path: an aircraft folder ``X/`` holding
``X/X.xml``, or the model's ``.xml`` file itself. Engines and systems come
from the aircraft folder where it has them (``Engines/``, ``Systems/``, as
JSBSim looks there first) and otherwise from the package's shared folders.

Some shipped models carry run-time directives as direct children of their
``<fdm_config>``: ``<input port=...>`` opens a TCP server (the 737 opens ports
5137 and 5139 on 0.0.0.0) and ``<output type="SOCKET"|"CSV"|...>`` opens a
socket or writes a file in the working directory. JSBSim acts on them while
loading, before any call could disable them, so here they never reach it:
the aircraft folder is copied into a private temporary JSBSim root, every
``<input>``/``<output>`` that is a direct child of a file's root element is
removed (files whose root element is one are deleted), and JSBSim loads the
copy. With ``strip_directives=False`` a model with directives is refused
instead. The copy is checked again after stripping.

JSBSim's console messages go to a collecting logger (:class:`MessageLog`),
never to stdout: library code does not print.
"""

from __future__ import annotations

import difflib
import shutil
import tempfile
import xml.etree.ElementTree as ET
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from hil.jsbsim.errors import INSTALL_HINT, JSBSimError, JSBSimMissingError, ModelNotFoundError, SocketDirectiveError

#: Direct children of a model file's root element that JSBSim acts on at load time.
DIRECTIVE_TAGS = ("input", "output")


def import_jsbsim() -> Any:
    """The ``jsbsim`` module, or :class:`JSBSimMissingError` saying how to install it."""
    try:
        import jsbsim
    except ImportError as exc:
        raise JSBSimMissingError(f"the jsbsim package is not installed: {INSTALL_HINT}") from exc
    return jsbsim


def package_root() -> Path:
    """The ``jsbsim`` package's data root (``aircraft/``, ``engine/``, ``systems/``)."""
    return Path(import_jsbsim().get_default_root_dir())


def shipped_models() -> list[str]:
    """Names of the models in the package's ``aircraft/`` folder."""
    aircraft = package_root() / "aircraft"
    return sorted(p.name for p in aircraft.iterdir() if (p / f"{p.name}.xml").is_file())


@dataclass(frozen=True)
class ModelSource:
    """Where a model lives: its name, the aircraft folder and the model file."""

    name: str
    folder: Path
    xml: Path
    shipped: bool


def find_model(model: str) -> ModelSource:
    """Resolve a model name (shipped) or path (user folder or file); :class:`ModelNotFoundError` otherwise."""
    if not model or not str(model).strip():
        raise ModelNotFoundError(
            "no JSBSim model named: give a shipped model name (e.g. c172p) or a path to a model folder"
        )
    path = Path(model).expanduser()
    if path.suffix == ".xml" and path.is_file():
        return ModelSource(path.stem, path.parent, path, shipped=False)
    if path.is_dir():
        xml = path / f"{path.name}.xml"
        if not xml.is_file():
            raise ModelNotFoundError(
                f"JSBSim model folder {str(path)!r} has no {xml.name} (a model folder X/ holds X/X.xml)"
            )
        return ModelSource(path.name, path, xml, shipped=False)
    if "/" in str(model) or str(model).endswith(".xml"):
        raise ModelNotFoundError(f"JSBSim model path {str(model)!r} does not exist")
    folder = package_root() / "aircraft" / model
    xml = folder / f"{model}.xml"
    if xml.is_file():
        return ModelSource(model, folder, xml, shipped=True)
    names = shipped_models()
    close = difflib.get_close_matches(model, names, n=3)
    hint = f"; did you mean {close}?" if close else ""
    raise ModelNotFoundError(
        f"no JSBSim model named {model!r} in the jsbsim package ({package_root()}/aircraft){hint} "
        f"shipped models: {', '.join(names)}; or give a path to a model folder"
    )


@dataclass(frozen=True)
class Directive:
    """One stripped ``<input>``/``<output>`` directive: file, tag and attributes."""

    file: str
    tag: str
    attributes: dict[str, str]

    def describe(self) -> str:
        attrs = " ".join(f'{k}="{v}"' for k, v in self.attributes.items())
        return f"{self.file}: <{self.tag} {attrs}>"


def find_directives(folder: Path) -> list[Directive]:
    """Every load-time ``<input>``/``<output>`` directive in the XML files under ``folder``."""
    found = []
    for path in sorted(folder.rglob("*.xml")):
        root = _parse(path)
        if root is None:
            continue
        rel = str(path.relative_to(folder))
        if root.tag in DIRECTIVE_TAGS:
            found.append(Directive(rel, root.tag, dict(root.attrib)))
        found += [Directive(rel, el.tag, dict(el.attrib)) for el in root if el.tag in DIRECTIVE_TAGS]
    return found


def _parse(path: Path) -> ET.Element | None:
    try:
        return ET.parse(path).getroot()
    except ET.ParseError:
        return None  # not an XML JSBSim could read either; JSBSim reports it if it loads the file


def _strip(folder: Path) -> None:
    """Remove the directives in place (only files that have any are rewritten)."""
    for path in sorted(folder.rglob("*.xml")):
        root = _parse(path)
        if root is None:
            continue
        if root.tag in DIRECTIVE_TAGS:
            path.unlink()
            continue
        children = [el for el in root if el.tag in DIRECTIVE_TAGS]
        if children:
            for el in children:
                root.remove(el)
            ET.ElementTree(root).write(path, encoding="utf-8", xml_declaration=True)


@dataclass(frozen=True)
class PreparedModel:
    """A model copied into a private JSBSim root with its directives stripped."""

    source: ModelSource
    root: Path
    stripped: tuple[Directive, ...]


def _shared_root(source: ModelSource) -> Path:
    """The JSBSim root whose ``engine/`` and ``systems/`` the model uses.

    A user model inside a JSBSim root (``ROOT/aircraft/X/``) uses that root's
    shared folders, checked for directives too (they are linked, not copied, so
    they cannot be stripped); any other model uses the package's.
    """
    candidate = source.folder.parent.parent
    if source.shipped or source.folder.parent.name != "aircraft" or not (candidate / "engine").is_dir():
        return package_root()
    for shared_dir in ("engine", "systems"):
        if (candidate / shared_dir).is_dir():
            found = find_directives(candidate / shared_dir)
            if found:
                listed = "; ".join(d.describe() for d in found)
                raise SocketDirectiveError(
                    f"{candidate / shared_dir} holds input/output directives ({listed}); refused"
                )
    return candidate


@contextmanager
def prepared_model(model: str, *, strip_directives: bool = True) -> Iterator[PreparedModel]:
    """Copy ``model`` into a temporary JSBSim root without directives; removed on exit."""
    source = find_model(model)
    directives = find_directives(source.folder)
    if directives and not strip_directives:
        listed = "; ".join(d.describe() for d in directives)
        raise SocketDirectiveError(
            f"JSBSim model {source.name!r} declares input/output directives that open sockets or write files "
            f"({listed}); refused (strip them, the default, or remove them from {source.folder})"
        )
    shared = _shared_root(source)
    root = Path(tempfile.mkdtemp(prefix=f"jsbsim-{source.name}-"))
    try:
        target = root / "aircraft" / source.name
        shutil.copytree(source.folder, target, symlinks=False)
        if source.xml.parent != source.folder or source.xml.stem != source.folder.name:
            shutil.copy2(source.xml, target / f"{source.name}.xml")
        for shared_dir in ("engine", "systems"):
            (root / shared_dir).symlink_to(shared / shared_dir, target_is_directory=True)
        _strip(target)
        left = find_directives(target)
        if left:
            raise JSBSimError(f"stripping the directives of {source.name!r} left {[d.describe() for d in left]}")
        yield PreparedModel(source=source, root=root, stripped=tuple(directives))
    finally:
        shutil.rmtree(root, ignore_errors=True)


class MessageLog:
    """Collects JSBSim's log records (level, text) instead of printing them."""

    def __init__(self) -> None:
        self.records: list[tuple[int, str]] = []

    def text(self, *, min_level: int = 0) -> str:
        return "".join(text for level, text in self.records if level >= min_level)


def _collecting_logger(jsbsim: Any, log: MessageLog) -> Any:
    class _Collector(jsbsim.FGLogger):
        def __init__(self) -> None:
            super().__init__()
            self._level = 0
            self._parts: list[str] = []

        def set_level(self, level: Any) -> None:
            self._level = int(level)
            self._parts = []

        def file_location(self, filename: str, line: int) -> None:
            self._parts.append(f"{filename}:{line}: ")

        def message(self, message: str) -> None:
            self._parts.append(message)

        def format(self, format: Any) -> None:
            return None

        def flush(self) -> None:
            if self._parts:
                log.records.append((self._level, "".join(self._parts)))
                self._parts = []

    return _Collector()


def open_fdm(prepared: PreparedModel, log: MessageLog) -> Any:
    """A ``FGFDMExec`` with the prepared model loaded, messages collected in ``log``."""
    jsbsim = import_jsbsim()
    jsbsim.set_logger(_collecting_logger(jsbsim, log))
    fdm = jsbsim.FGFDMExec(str(prepared.root))
    fdm.set_debug_level(0)
    try:
        loaded = fdm.load_model(prepared.source.name)
    except Exception as exc:  # JSBSim raises its BaseError or a RuntimeError while parsing
        raise JSBSimError(f"JSBSim could not load model {prepared.source.name!r}: {exc}; {log.text()[-400:]}") from exc
    if not loaded:
        raise JSBSimError(f"JSBSim could not load model {prepared.source.name!r}: {log.text()[-400:]}")
    return fdm
