"""What a draw script reads: a plan's saved results through its index, and a figure's manifest.

The pipeline runs each draw script of ``replication/`` with the plan's index in
``$PISRL_RESULTS`` and its output folder in ``$PISRL_OUT`` (:data:`ENV_RESULTS`, :data:`ENV_OUT`);
:func:`draw_context` reads them into a :class:`DrawContext`: every unit of the plan as a
:class:`UnitResult` (its kind, seed, configuration, key and result folder), checked before its
files are read, and :meth:`DrawContext.manifest` names the units a figure was drawn from.

Imports: :mod:`pisrl.experiments.cache`, :mod:`pisrl.experiments.units`,
:mod:`pisrl.experiments.storage` and the standard library.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path

from pisrl.experiments import storage
from pisrl.experiments.cache import check_unit, is_complete
from pisrl.experiments.units import DEFAULT_ROOT_SEED

ENV_RESULTS = "PISRL_RESULTS"
ENV_OUT = "PISRL_OUT"
ENV_PROFILE = "PISRL_PROFILE"
#: The output folder a draw's files are published into (``$PISRL_OUT`` may be a staging folder).
ENV_PUBLISH = "PISRL_PUBLISH"


@dataclass(frozen=True)
class UnitResult:
    """A unit of a plan as a draw script sees it; ``dir`` is its result folder."""

    name: str
    kind: str
    seed: int
    config: Mapping
    key: str
    dir: Path
    inputs: tuple[str, ...]

    @property
    def complete(self) -> bool:
        return is_complete(self.dir, self.key)

    def timing(self) -> dict:
        try:
            return storage.read_json(self.dir / "timing.json")
        except (OSError, ValueError):
            return {}


@dataclass(frozen=True)
class DrawContext:
    """Where a draw script reads results (``units``) and writes its figure (``out_dir``)."""

    out_dir: Path
    profile: str
    root_seed: int
    units: Mapping[str, UnitResult]
    index_path: Path

    def of_kind(self, kind: str, *, complete_only: bool = True) -> list[UnitResult]:
        """The units of ``kind`` in plan order (by default only the complete ones)."""
        return [
            u for u in self.units.values() if u.kind == kind and (u.complete or not complete_only)
        ]

    def __getitem__(self, name: str) -> UnitResult:
        try:
            return self.units[name]
        except KeyError:
            raise KeyError(f"no unit named {name!r} in {self.index_path}") from None

    def require(self, name: str) -> Path:
        """The result folder of unit ``name``; a clear error when it has not been computed."""
        u = self[name]
        complete, problems = check_unit(u.dir, u.key)
        if not complete:
            why = f" ({'; '.join(problems)})" if problems else ""
            raise FileNotFoundError(
                f"the results of {name!r} are missing in {u.dir}{why}; "
                "run `python -m pisrl.experiments.replicate`"
            )
        return u.dir

    def manifest(self, *, config: Mapping, seeds, units: Iterable[str], extra=None) -> dict:
        """:func:`pisrl.experiments.storage.manifest` plus the keys of the units a figure was drawn
        from.

        The wall time is the sum of the units' compute times (from their ``timing.json``).
        """
        names = list(units)
        wall = sum(float(self[n].timing().get("wall_time_s", 0.0)) for n in names)
        more = {
            "profile": self.profile,
            "root_seed": self.root_seed,
            "units": {n: self[n].key for n in names},
        }
        if extra:
            more.update(extra)
        return output_manifest(
            self.out_dir,
            config=config,
            seeds=seeds,
            wall_time_s=wall,
            command=os.environ.get("PISRL_COMMAND") or "python -m pisrl.experiments.replicate",
            extra=more,
        )


def output_manifest(out_dir: str | os.PathLike, **fields) -> dict:
    """:func:`pisrl.experiments.storage.manifest` for a file drawn into ``out_dir``.

    A draw changes the files of its own output folder (``paper_figures/`` is tracked), so
    ``git_dirty`` says whether the tree has uncommitted changes *outside* the folder the draw
    publishes into (``$PISRL_PUBLISH``, else ``out_dir``): the code and everything else the
    figure depends on.
    """
    out = storage.manifest(**fields)
    folder = Path(os.environ.get(ENV_PUBLISH) or out_dir).resolve()
    top = storage._git("rev-parse", "--show-toplevel")
    if out["git_commit"] is not None and top:
        try:
            rel = folder.relative_to(Path(top).resolve()).as_posix()
        except ValueError:  # the folder is outside the repository
            rel = None
        pathspec = ["--", ".", f":(top,exclude){rel}"] if rel not in (None, ".") else []
        status = storage._git("status", "--porcelain", "--untracked-files=no", *pathspec)
        out["git_dirty"] = None if status is None else bool(status)
    return out


def load_index(path: str | os.PathLike) -> tuple[dict, Path]:
    """Read a plan's index; return it with the cache folder its unit folders are relative to."""
    path = Path(path)
    try:
        index = storage.read_json(path)
    except FileNotFoundError:
        raise FileNotFoundError(
            f"no results index at {path}; run `python -m pisrl.experiments.replicate` first"
        ) from None
    return index, path.resolve().parent.parent


def draw_context(
    index: str | os.PathLike | None = None, out_dir: str | os.PathLike | None = None
) -> DrawContext:
    """The draw context of a ``replication/`` script.

    The pipeline passes the index in ``$PISRL_RESULTS`` and the output folder in ``$PISRL_OUT``;
    a script run by hand falls back to the paper profile's index in ``./.pisrl-cache`` and
    ``./paper_figures``.
    """
    if index is None:
        index = os.environ.get(ENV_RESULTS) or (
            Path(".pisrl-cache") / "runs" / f"paper-{DEFAULT_ROOT_SEED}.json"
        )
    if out_dir is None:
        out_dir = os.environ.get(ENV_OUT) or "paper_figures"
    data, cache = load_index(index)
    units = {
        name: UnitResult(
            name=name,
            kind=u["kind"],
            seed=int(u["seed"]),
            config=u["config"],
            key=u["key"],
            dir=cache / u["dir"],
            inputs=tuple(u.get("inputs", ())),
        )
        for name in data.get("order", sorted(data["units"]))
        for u in (data["units"][name],)
    }
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    return DrawContext(
        out_dir=out,
        profile=str(data.get("profile")),
        root_seed=int(data.get("root_seed", 0)),
        units=units,
        index_path=Path(index),
    )
