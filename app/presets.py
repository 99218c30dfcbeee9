"""Transfer-function presets: the built-in ones for CT in HU and the user's own, stored as JSON (no Qt).

A preset sets the transfer function's mode, threshold (``lo``), upper edge (``hi``, windows only) and soft edge.
The user's presets live in ``presets.json`` in the viewer's configuration folder (platformdirs; the environment
variable FVR_CONFIG_DIR replaces the folder, e.g. for tests); a presets file can also be saved anywhere and
loaded again. The file::

    {"format": "fvr-presets", "version": 1,
     "presets": [{"name": "Bone", "mode": "above", "lo": 250, "hi": null, "soft": 100, "units": "HU",
                  "description": "..."}]}
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import asdict, dataclass
from pathlib import Path

from fvr_core import TransferFunction

__all__ = [
    "BUILTIN_PRESETS",
    "Preset",
    "PresetError",
    "PresetStore",
    "load_presets",
    "save_presets",
    "user_presets_path",
]

FORMAT, VERSION = "fvr-presets", 1


class PresetError(ValueError):
    """A presets file that cannot be read (the message names the file and what is wrong)."""


@dataclass(frozen=True)
class Preset:
    """A named transfer function; ``units`` is the data's unit it is meant for ('HU': CT), '' for any."""

    name: str
    mode: str
    lo: float
    hi: float | None = None
    soft: float = 0.0
    units: str = ""
    description: str = ""

    def __post_init__(self) -> None:
        if not self.name.strip():
            raise ValueError("a preset needs a name")
        self.transfer()  # the transfer function's own checks (mode, finite edges, hi above lo, soft >= 0)

    def transfer(self) -> TransferFunction:
        return TransferFunction(
            self.mode,
            float(self.lo),  # type: ignore[arg-type] # checked there
            None if self.mode != "window" else self.hi,
            float(self.soft),
        )

    def fits(self, units: str) -> bool:
        """Whether the preset is meant for data in ``units`` (presets without units fit any data)."""
        return not self.units or self.units == units

    @classmethod
    def from_transfer(cls, name: str, tf: TransferFunction, units: str = "", description: str = "") -> Preset:
        return cls(
            name.strip(),
            tf.mode,
            float(tf.lo),
            tf.hi if tf.mode == "window" else None,
            float(tf.soft),
            units,
            description,
        )

    @classmethod
    def from_dict(cls, d: dict) -> Preset:
        if not isinstance(d, dict):
            raise TypeError(f"a preset must be an object, got {type(d).__name__}")
        unknown = set(d) - {"name", "mode", "lo", "hi", "soft", "units", "description"}
        if unknown:
            raise ValueError(f"unknown keys {sorted(unknown)}")

        def number(key: str, default: float | None = None) -> float | None:
            v = d.get(key, default)
            if v is None:
                return None
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
                raise ValueError(f"{key!r} must be a finite number, got {v!r}")
            return float(v)

        lo = number("lo")
        if lo is None:
            raise ValueError("'lo' (the threshold) is missing")
        return cls(
            str(d.get("name", "")),
            str(d.get("mode", "above")),
            lo,
            number("hi"),
            number("soft", 0.0) or 0.0,
            str(d.get("units", "")),
            str(d.get("description", "")),
        )


#: for CT in Hounsfield units: what each shows is in its description
BUILTIN_PRESETS: tuple[Preset, ...] = (
    Preset("Bone", "above", 250.0, None, 100.0, "HU", "cortical and trabecular bone, teeth; soft tissue gone"),
    Preset(
        "Soft tissue + bone",
        "above",
        -20.0,
        None,
        60.0,
        "HU",
        "muscle, organs and bone; air and fat (below about -50 HU) gone",
    ),
    Preset("Lung", "window", -950.0, -300.0, 50.0, "HU", "aerated lung between the outside air and soft tissue"),
    Preset(
        "Contrast vessels",
        "window",
        150.0,
        600.0,
        50.0,
        "HU",
        "iodine-filled vessels (about 150-500 HU); dense bone above 600 HU gone",
    ),
)


def user_presets_path() -> Path:
    """``presets.json`` in the viewer's configuration folder (FVR_CONFIG_DIR when set)."""
    folder = os.environ.get("FVR_CONFIG_DIR")
    if not folder:
        import platformdirs

        folder = platformdirs.user_config_dir("fvr-viewer", appauthor=False)
    return Path(folder) / "presets.json"


def load_presets(path: str | Path) -> list[Preset]:
    """The presets in a presets file; raises PresetError naming the file and the problem."""
    path = Path(path)
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise PresetError(f"{path}: cannot be read ({exc.strerror or exc})") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise PresetError(f"{path.name}: not a presets file (not JSON: {exc})") from None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT or not isinstance(doc.get("presets"), list):
        raise PresetError(f'{path.name}: not a presets file (expected {{"format": "{FORMAT}", "presets": [...]}}}})')
    if not isinstance(doc.get("version"), int) or doc["version"] > VERSION:
        raise PresetError(
            f"{path.name}: presets file version {doc.get('version')!r}; this viewer reads version {VERSION}"
        )
    out = []
    for i, item in enumerate(doc["presets"]):
        try:
            out.append(Preset.from_dict(item))
        except (ValueError, TypeError) as exc:
            raise PresetError(f"{path.name}: preset {i + 1}: {exc}") from None
    return out


def save_presets(path: str | Path, presets: list[Preset]) -> None:
    """Write ``presets`` to ``path`` (replacing it whole: a crash never leaves half a file)."""
    from fvr_core.display import publish

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    doc = {"format": FORMAT, "version": VERSION, "presets": [asdict(p) for p in presets]}
    text = json.dumps(doc, indent=2, allow_nan=False)

    def write(tmp: Path) -> None:
        tmp.write_text(text, encoding="utf-8")

    publish([(path, write)], overwrite=True)


class PresetStore:
    """The built-in presets and the user's, kept in ``path`` (default :func:`user_presets_path`).

    ``problem`` is why the user's file could not be read at start (it is then left alone until a save)."""

    def __init__(self, path: str | Path | None = None) -> None:
        self.path = Path(path) if path is not None else user_presets_path()
        self.user: list[Preset] = []
        self.problem = ""
        if self.path.exists():
            try:
                self.user = load_presets(self.path)
            except PresetError as exc:
                self.problem = str(exc)

    def for_units(self, units: str) -> tuple[list[Preset], list[Preset]]:
        """(built-in, user) presets that fit data in ``units``."""
        return [p for p in BUILTIN_PRESETS if p.fits(units)], [p for p in self.user if p.fits(units)]

    def add(self, preset: Preset) -> None:
        """Add (or replace, by name and units) a user preset and save the user's file."""
        self.user = [p for p in self.user if (p.name, p.units) != (preset.name, preset.units)] + [preset]
        save_presets(self.path, self.user)
        self.problem = ""

    def merge(self, presets: list[Preset]) -> int:
        """Add loaded presets (same name and units: replaced); saves; returns how many were added."""
        for p in presets:
            self.user = [q for q in self.user if (q.name, q.units) != (p.name, p.units)] + [p]
        save_presets(self.path, self.user)
        self.problem = ""
        return len(presets)

    def export(self, path: str | Path) -> int:
        """Save the user's presets (or the built-in ones when there are none) to another file."""
        presets = self.user or list(BUILTIN_PRESETS)
        save_presets(path, presets)
        return len(presets)
