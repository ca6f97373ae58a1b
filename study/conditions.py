"""Viewing conditions: what the participant's browser reports, and the study's exclusion rules.

The front end sends, with the session start, ``viewing``::

    {"screen_width_px": 1920, "screen_height_px": 1080, "device_pixel_ratio": 2.0,
     "viewport_width_px": 1600, "viewport_height_px": 900, "input": "mouse", "browser": "Chrome 131"}

(``screen`` is ``window.screen`` in CSS pixels, the viewport ``innerWidth × innerHeight``,
``input`` ``mouse`` or ``touch`` from the primary pointer, ``browser`` the family and major
version only — never the user-agent string). The manifest's ``viewing`` option excludes
participants before they start::

    "viewing": {"min_viewport_width_px": 1000, "min_viewport_height_px": 600,
                "min_screen_width_px": 1280, "min_screen_height_px": 0, "exclude_touch": true}

An excluded start is refused (403, the reason in the message), is recorded without any
identifier in the ``exclusions`` table, and does not use up a token or Prolific ID: the person
can come back on a larger screen. When a study has rules, a start without ``viewing`` is
refused too (its conditions cannot be checked).
"""

from __future__ import annotations

import math
import re

from reference.errors import StereofxError

VIEWING_KEYS = ("screen_width_px", "screen_height_px", "device_pixel_ratio", "viewport_width_px",
                "viewport_height_px", "input", "browser")
INPUTS = ("mouse", "touch", "unknown")
BROWSER_RE = re.compile(r"^[A-Za-z0-9 ._-]{1,40}$")
RULE_KEYS = ("min_screen_width_px", "min_screen_height_px", "min_viewport_width_px", "min_viewport_height_px",
             "exclude_touch")
MAX_PX = 100_000


def normalise_rules(rules) -> dict:
    """The manifest's ``viewing`` option, checked; ``{}`` when absent (nobody is excluded)."""
    if rules is None:
        return {}
    if not isinstance(rules, dict):
        raise StereofxError(f"manifest option 'viewing' must be an object, got {type(rules).__name__}")
    unknown = set(rules) - set(RULE_KEYS)
    if unknown:
        raise StereofxError(f"unknown 'viewing' rule(s) {sorted(unknown)}; known: {list(RULE_KEYS)}")
    out = {}
    for k, v in rules.items():
        if k == "exclude_touch":
            if not isinstance(v, bool):
                raise StereofxError(f"'viewing' rule 'exclude_touch' must be true or false, got {v!r}")
        elif isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= MAX_PX:
            raise StereofxError(f"'viewing' rule {k!r} must be an integer number of pixels in [0, {MAX_PX}], got {v!r}")
        out[k] = v
    return out


def validate_viewing(data) -> dict:
    """A reported ``viewing`` object, checked key by key (raises StereofxError naming the problem)."""
    if not isinstance(data, dict):
        raise StereofxError(f"viewing must be an object, got {type(data).__name__}")
    keys = set(data)
    if keys != set(VIEWING_KEYS):
        missing, extra = sorted(set(VIEWING_KEYS) - keys), sorted(str(k)[:30] for k in keys - set(VIEWING_KEYS))
        raise StereofxError(f"viewing needs exactly the keys {list(VIEWING_KEYS)}; missing {missing}, unknown {extra[:5]}")
    out = {}
    for k in VIEWING_KEYS:
        v = data[k]
        if k == "device_pixel_ratio":
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or not 0 < v <= 16:
                raise StereofxError(f"viewing.device_pixel_ratio must be a number in (0, 16], got {str(v)[:20]!r}")
            out[k] = float(v)
        elif k == "input":
            if v not in INPUTS:
                raise StereofxError(f"viewing.input must be one of {', '.join(INPUTS)}, got {str(v)[:20]!r}")
            out[k] = v
        elif k == "browser":
            if not isinstance(v, str) or not BROWSER_RE.match(v):
                raise StereofxError("viewing.browser must be 1-40 letters, digits, spaces or ._- (family and version)")
            out[k] = v
        else:
            if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v <= MAX_PX:
                raise StereofxError(f"viewing.{k} must be an integer in [0, {MAX_PX}], got {str(v)[:20]!r}")
            out[k] = v
    return out


def exclusion_reason(rules: dict, viewing: dict | None) -> str | None:
    """Why ``viewing`` breaks ``rules`` (a sentence for the participant), or None when it passes."""
    if not rules:
        return None
    if viewing is None:
        return "this study checks the screen before it starts, and your browser did not report it"
    checks = (("min_viewport_width_px", "viewport_width_px", "browser window is", "wide"),
              ("min_viewport_height_px", "viewport_height_px", "browser window is", "tall"),
              ("min_screen_width_px", "screen_width_px", "screen is", "wide"),
              ("min_screen_height_px", "screen_height_px", "screen is", "tall"))
    for rule, key, what, dim in checks:
        if viewing[key] < rules.get(rule, 0):
            return (f"this study needs a {what.split()[0]} at least {rules[rule]} pixels {dim}; "
                    f"your {what} {viewing[key]} pixels {dim}")
    if rules.get("exclude_touch") and viewing["input"] == "touch":
        return "this study is made for a mouse or trackpad, not a touch screen"
    return None


def rule_name(reason: str) -> str:
    """A short category of an exclusion reason for the analysis' counts."""
    if "touch" in reason:
        return "touch"
    if "window" in reason:
        return "small viewport"
    if "screen is" in reason:
        return "small screen"
    return "not reported"
