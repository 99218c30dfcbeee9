"""EffectsModel: the colour classes, depth cue and shading the viewer draws, and their edit rules (no Qt).

The signals are psygnal's, as the ViewModel's: the rules run and are tested without a display. The render
scheduler reads :attr:`EffectsModel.effects` into each request (``fvr_core.effects``).
"""

from __future__ import annotations

from dataclasses import replace

from psygnal import Signal

from fvr_core import TransferFunction
from fvr_core.classes import ColourClass, load_presets
from fvr_core.effects import Effects

from .model import ViewModel

__all__ = ["EffectsModel"]


class EffectsModel:
    """What is drawn beyond the grey transfer function (an :class:`~fvr_core.effects.Effects`).

    Signals
    -------
    changed(object, bool)
        The new Effects and whether the change is finished (False: the middle of a drag).
    """

    changed = Signal(object, bool)

    def __init__(self, view: ViewModel) -> None:
        self._view = view
        self._effects = Effects()
        self.presets: dict[str, list[ColourClass]] = load_presets()
        self.preset = ""  # the name of the preset the classes came from ("" : none)

    @property
    def effects(self) -> Effects:
        return self._effects

    def set_effects(self, effects: Effects, finished: bool = True) -> None:
        """Replace the effects; emits ``changed`` on a real change, and always when ``finished``."""
        if not isinstance(effects, Effects):
            raise TypeError(f"`effects` must be an Effects, got {type(effects).__name__}")
        changed = effects != self._effects
        self._effects = effects
        if changed or finished:
            self.changed.emit(effects, finished)

    def restore(self, effects: Effects, preset: str | None = None) -> None:
        """Set ``effects`` back (undo, redo, a file's remembered effects): a finished change. The preset named is
        ``preset`` if it is a known one, else the one whose classes these are, else the present one while
        classes remain (they were edited from it)."""
        named = [p for p, classes in self.presets.items() if tuple(classes) == effects.classes]
        if preset in self.presets and effects.classes:
            self.preset = preset
        elif named:
            self.preset = named[0]
        elif not effects.classes:
            self.preset = ""
        self.set_effects(effects, finished=True)

    def set_preset(self, name: str) -> None:
        """Colour classes from a preset of ``resources/class_presets.json`` ("" : no classes, grey)."""
        if name and name not in self.presets:
            raise ValueError(f"unknown colour-class preset {name!r}; choose one of {', '.join(self.presets)}")
        self.preset = name
        self.set_effects(replace(self._effects, classes=tuple(self.presets[name]) if name else ()))

    def set_class_edges(self, index: int, lo: float, hi: float, finished: bool) -> None:
        """Move class ``index``'s edges as its histogram region was dragged to [lo, hi] (data units, snapped
        to whole values on integer data): a window takes both, 'above' its lower edge, 'below' its upper."""
        classes = list(self._effects.classes)
        if not 0 <= index < len(classes):
            raise IndexError(f"class index {index} is out of range: there are {len(classes)} classes")
        lo, hi = sorted((self._view.snap(lo), self._view.snap(hi)))
        c = classes[index]
        tf = c.transfer
        if tf.mode == "window":
            new = TransferFunction(tf.mode, lo, hi, tf.soft)
        elif tf.mode == "above":
            new = TransferFunction(tf.mode, lo, None, tf.soft)
        else:
            new = TransferFunction(tf.mode, hi, None, tf.soft)
        classes[index] = replace(c, transfer=new)
        self.set_effects(replace(self._effects, classes=tuple(classes)), finished)

    def set_depth(self, strength: float, finished: bool = True) -> None:
        """Depth-cue strength 0 (off) .. 1 (the far side black)."""
        self.set_effects(replace(self._effects, depth=float(strength)), finished)

    def set_shading(self, relief_px: float, light_deg: float, finished: bool = True) -> None:
        """Shading relief in pixel sizes (0: off) and the light's angle in the image plane (degrees)."""
        self.set_effects(replace(self._effects, relief_px=float(relief_px), light_deg=float(light_deg)), finished)
