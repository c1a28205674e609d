"""One configuration for the three stages, readable from TOML (``occlupose track --config FILE``).

Sections mirror :class:`~occlupose.tracker.TrackerConfig`: ``[hmm]``, ``[observation]`` and
``[grid]`` (stage 1), ``[labelling]`` (stage 2), ``[likelihood]``, ``[occlusion]`` and
``[tracker]`` (stage 3). Every key is optional; unknown sections or keys, wrong types and
out-of-range values are errors naming the key. :func:`defaults_toml` prints every default with a
one-line comment.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

from ._validate import read_toml
from .errors import OcclusionPoseError
from .tracker import TrackerConfig

__all__ = ["ConfigError", "load_config", "config_from_dict", "defaults_toml"]

COMMENTS = {
    "hmm": {"alpha": "O -> E transition per frame (paper IV)", "beta": "E -> M transition per frame (paper IV)",
            "gamma": "M -> E transition per frame (paper IV)", "psi": "M -> O transition per frame (paper IV: e^-38)"},
    "observation": {"f_occupied": "f on the measured surface", "f_free": "f where the ray passes through the cell",
                    "f_unknown": "f behind the surface or without a reading (uninformative)",
                    "band_cells": "surface band half-width, in cells", "ramp_cells": "ramp width beyond the band, in cells",
                    "noise_sigmas": "band widening, in sensor sigmas", "noise_a_m": "sensor sigma at z0 (Nguyen 2012), m",
                    "noise_b_per_m": "sensor sigma growth (Nguyen 2012), 1/m", "noise_z0_m": "sensor sigma reference depth, m",
                    "ramp_sigmas": "ramp widening, in sensor sigmas", "quantisation_per_m": "disparity step / depth^2 (Kinect v1), 1/m"},
    "grid": {"floor": "smallest probability kept (no underflow)", "initial": "initial (O, M, E) of every cell",
             "far_after_frames": "a cell first seen after its pixel read nothing for this many frames, never hidden, starts from A's stationary mix (0: off)"},
    "labelling": {"connectivity": "6, 18 or 26 neighbours", "min_cells": "smallest component kept",
                  "match_distance_m": "largest centre move between frames, m", "max_missed_frames": "frames a lost label is kept",
                  "stack_gap_m": "join components one above the other within this gap, m (0: off)"},
    "likelihood": {"D_m": "the paper's D (100 mm), m", "f_mismatch": "f on pixels in one silhouette only",
                   "subsample": "pixel stride of the hypothesis renderer", "soft_silhouette": "count depth-matching pixels outside the mask",
                   "occlusion_aware": "no cost where the measured surface is in front of the model, for methods that handle occlusion (ours)"},
    "occlusion": {"spheres_per_part": "spheres per body part (Fig. 6b)", "hidden_fraction": "a part is hidden above this fraction of unseen spheres",
                  "surface_offset": "sphere test point towards the camera, in radii", "widen": "diffusion factor for a part visible again"},
    "tracker": {"method": "ours, apf or ps", "n_particles": "particles (0 = the method's paper setting)",
                "n_layers": "annealing layers (0 = the method's paper setting)",
                "survival": "annealing survival rate ESS/N per layer, APF and OURS (0 = the method's setting)", "min_person_cells": "smallest label taken for a person",
                "reinit_after_frames": "frames paused before restarting from the label", "hold_still_people": "keep a tracked body's cells moving",
                "find_still_people": "look for people standing or seated still (static, person-shaped clusters) every second",
                "occlusion_handling": "estimate only visible parts, and use the occlusion-aware pixels (default: for ours only)", "pose_prior": "weight of the rest-pose prior on limbs",
                "heading_prior": "weight of the prior that a walking person faces where they walk",
                "facing_prior": "weight of the prior that a person not walking faces the cameras, not away",
                "floor_prior": "cost of a body part 10 cm under the floor (quadratic)",
                "crown_prior": "cost of a body whose top is 10 cm under the highest point its label measures above it (quadratic)",
                "body_height_m": "body height, m (0 = from the label's top in the first frames)",
                "body_width_m": "shoulder breadth, m (0 = from the label's width in the first frames)",
                "floor_z_m": "height of the floor in the world frame, m",
                "hidden_legs_on_floor": "hidden legs stand on the floor under the pelvis",
                "grow_body": "a body built shorter than the label shows over its head grows to it",
                "reid_window_s": "a person whose label is lost keeps their ID and body this long (s; 0 = off)",
                "reid_gate_m": "a new label this close to where a lost person was heading is taken for them, m"},
}
_SECTIONS = ("hmm", "observation", "labelling", "likelihood", "occlusion")


class ConfigError(OcclusionPoseError, ValueError):
    """A configuration file or dictionary is not valid."""


def _build(defaults, values: dict, section: str, skip=()):
    """``defaults`` (a frozen dataclass instance: the tracker's defaults) with ``values`` replaced."""
    names = [f.name for f in dataclasses.fields(defaults) if f.name not in skip]
    unknown = sorted(set(values) - set(names))
    if unknown:
        raise ConfigError(f"[{section}]: unknown key {unknown[0]!r} (expected one of: {', '.join(names)})")
    for key, value in values.items():
        default = getattr(defaults, key)
        if default is not None and not isinstance(default, tuple) and type(value) is not type(default) and not (
                isinstance(default, float) and type(value) is int):
            raise ConfigError(f"[{section}]: {key!r} must be {type(default).__name__}, got {type(value).__name__} {value!r}")
    try:
        return dataclasses.replace(defaults, **{k: tuple(v) if isinstance(v, list) else v for k, v in values.items()})
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"[{section}]: {exc}") from None


def config_from_dict(data: dict) -> TrackerConfig:
    """A :class:`TrackerConfig` from a dictionary of sections (as read from TOML)."""
    unknown = sorted(set(data) - set(COMMENTS))
    if unknown:
        raise ConfigError(f"unknown section [{unknown[0]}] (expected: {', '.join(COMMENTS)})")
    for name, section in data.items():
        if not isinstance(section, dict):
            raise ConfigError(f"[{name}] must be a table, got {type(section).__name__}")
    # every key left out keeps the tracker's default (TrackerConfig's, which for the likelihood are
    # not LikelihoodParams' own: the tracker turns our extensions on)
    base = TrackerConfig()
    objects = {"hmm": base.grid.hmm, "observation": base.grid.observation, "labelling": base.labelling,
               "likelihood": base.likelihood, "occlusion": base.occlusion}
    built = {name: _build(objects[name], data.get(name, {}), name) for name in _SECTIONS}
    grid = _build(base.grid, {**data.get("grid", {}), "hmm": built["hmm"], "observation": built["observation"]}, "grid")
    tracker = dict(data.get("tracker", {}))
    for key in ("n_particles", "n_layers", "survival", "body_height_m", "body_width_m"):
        if tracker.get(key) == 0:
            tracker[key] = None
    skip = ("grid", "labelling", "likelihood", "occlusion")
    config = _build(base, tracker, "tracker", skip)
    try:
        config.filter_settings()
    except ValueError as exc:
        raise ConfigError(f"[tracker]: {exc}") from None
    return dataclasses.replace(config, grid=grid, labelling=built["labelling"], likelihood=built["likelihood"],
                               occlusion=built["occlusion"])


def load_config(path) -> TrackerConfig:
    path = Path(path)
    data = read_toml(path, ConfigError, "configuration file")
    try:
        return config_from_dict(data)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None


def _toml(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return f'"{value}"'
    if isinstance(value, tuple):
        return "[" + ", ".join(_toml(v) for v in value) + "]"
    return repr(value)


def defaults_toml() -> str:
    """Every parameter with its default and a one-line comment, as a TOML file."""
    config = TrackerConfig()
    objects = {"hmm": config.grid.hmm, "observation": config.grid.observation, "grid": config.grid, "labelling": config.labelling,
               "likelihood": config.likelihood, "occlusion": config.occlusion, "tracker": config}
    lines = ["# occlupose configuration: every key is optional; these are the defaults (the paper's where it gives them)."]
    for section, comments in COMMENTS.items():
        lines += ["", f"[{section}]"]
        for key, comment in comments.items():
            value = getattr(objects[section], key)
            if value is None:
                value = 0 if key in ("n_particles", "n_layers", "survival", "body_height_m", "body_width_m") else None
            text = f"# {key} = (unset)" if value is None else f"{key} = {_toml(value)}"
            lines.append(f"{text:<44} # {comment}")
    return "\n".join(lines) + "\n"
