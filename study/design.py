"""Study design: the manifest, its validation, and each participant's randomised trial plan.

A study is a folder with ``study.json`` (the manifest) and its images. The manifest:

.. code-block:: json

    {
      "title": "Depth-aware photo effects",
      "question": "Which photo is more natural-looking? Click on it!",
      "method": "ours",
      "parts": [
        {"name": "bokeh", "items": [
          {"id": "0", "conditions": {"ours": "bokeh/0_ours.png", "baseline": "bokeh/0_baseline.png"}}
        ]}
      ]
    }

An item may also be written as ``{"id": "0", "pair": [{"image": ..., "label": ...}, {...}]}``
(a list of image pairs with method labels). An item with more than two conditions is shown
as every pair of its conditions. Defaults reproduce the thesis (SPEC.md §8): parts shown in
manifest order, question order and left/right placement randomised per participant from a
stored seed, no time limit, no going back, accumulated results shown at the end.
Options (all optional): ``consent`` (HTML file), ``instructions`` (list of HTML files),
``catch_trials`` (per part: a shown image against an obviously degraded copy),
``repeats`` (per part: pairs shown again at the end of the part with sides swapped),
``shuffle_parts``, ``randomize_order``, ``randomize_sides``, ``show_results``,
``access`` (``open`` | ``tokens`` | ``prolific``), ``completion_url``, ``preload_batch``,
``viewing`` (exclusion rules on the reported screen, viewport and input: :mod:`study.conditions`).
"""

from __future__ import annotations

import hashlib
import itertools
import json
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath

import numpy as np

from reference.errors import StereofxError

MANIFEST = "study.json"
THESIS_QUESTION = "Which photo is more natural-looking? Click on it!"
THESIS_PARTS = ("bokeh", "fog", "star")
CATCH_DIR = "_catch"
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".webp", ".gif")

DEFAULTS: dict = {
    "title": "Which photo looks more natural?",
    "question": THESIS_QUESTION,
    "method": None,
    "consent": None,
    "instructions": [],
    "catch_trials": 0,
    "repeats": 0,
    "shuffle_parts": False,
    "randomize_order": True,
    "randomize_sides": True,
    "show_results": True,
    "access": "open",
    "completion_url": None,
    "preload_batch": 4,
    "viewing": {},
}
ACCESS_MODES = ("open", "tokens", "prolific")
_KNOWN = set(DEFAULTS) | {"parts"}


@dataclass(frozen=True)
class Study:
    """A validated study: its folder, normalised manifest and design key."""

    path: Path
    manifest: dict
    key: str = field(default="")

    @property
    def parts(self) -> list[dict]:
        return self.manifest["parts"]

    @property
    def n_trials(self) -> int:
        return len(trial_plan(self, seed=0))

    def public_config(self) -> dict:
        """What the browser may see before starting: no paths, no access details."""
        m = self.manifest
        return {"title": m["title"], "question": m["question"], "parts": [p["name"] for p in m["parts"]],
                "show_results": m["show_results"], "access": m["access"], "completion_url": m["completion_url"],
                "preload_batch": m["preload_batch"], "has_consent": bool(m["consent"]),
                "n_instructions": len(m["instructions"]), "key": self.key[:16], "viewing": m["viewing"]}


def _safe_rel(path: str, what: str) -> str:
    if not isinstance(path, str) or not path:
        raise StereofxError(f"{what} must be a non-empty relative path, got {path!r}")
    p = PurePosixPath(path)
    if p.is_absolute() or ".." in p.parts or "\\" in path:
        raise StereofxError(f"{what} must be a relative path inside the study folder, got {path!r}")
    return str(p)


def _check_int(m: dict, name: str, lo: int, hi: int) -> None:
    v = m[name]
    if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
        raise StereofxError(f"manifest option {name!r} must be an integer in [{lo}, {hi}], got {v!r}")


def normalise_manifest(raw: dict) -> dict:
    """Validate a manifest dict and fill in defaults; raises StereofxError naming the problem."""
    if not isinstance(raw, dict):
        raise StereofxError(f"manifest must be a JSON object, got {type(raw).__name__}")
    unknown = set(raw) - _KNOWN
    if unknown:
        raise StereofxError(f"unknown manifest keys {sorted(unknown)}; known: {sorted(_KNOWN)}")
    m = {**DEFAULTS, **{k: v for k, v in raw.items() if k != "parts"}}
    for name in ("title", "question"):
        if not isinstance(m[name], str) or not m[name].strip():
            raise StereofxError(f"manifest {name!r} must be a non-empty string, got {m[name]!r}")
    for name in ("shuffle_parts", "randomize_order", "randomize_sides", "show_results"):
        if not isinstance(m[name], bool):
            raise StereofxError(f"manifest option {name!r} must be true or false, got {m[name]!r}")
    _check_int(m, "catch_trials", 0, 100)
    _check_int(m, "repeats", 0, 1000)
    _check_int(m, "preload_batch", 1, 100)
    if m["access"] not in ACCESS_MODES:
        raise StereofxError(f"manifest 'access' must be one of {', '.join(ACCESS_MODES)}, got {m['access']!r}")
    if m["consent"] is not None:
        m["consent"] = _safe_rel(m["consent"], "manifest 'consent'")
    if isinstance(m["instructions"], str):
        m["instructions"] = [m["instructions"]]
    m["instructions"] = [_safe_rel(p, "manifest 'instructions' entry") for p in m["instructions"]]
    if m["completion_url"] is not None and not (isinstance(m["completion_url"], str)
                                                and m["completion_url"].startswith(("https://", "http://"))):
        raise StereofxError(f"manifest 'completion_url' must be an http(s) URL, got {m['completion_url']!r}")
    from study.conditions import normalise_rules

    m["viewing"] = normalise_rules(m["viewing"])
    parts = raw.get("parts")
    if not isinstance(parts, list) or not parts:
        raise StereofxError("manifest 'parts' must be a non-empty list of {name, items}")
    out_parts, names = [], set()
    for pi, part in enumerate(parts):
        if not isinstance(part, dict) or not isinstance(part.get("name"), str) or not part["name"]:
            raise StereofxError(f"manifest part {pi} must be an object with a non-empty 'name'")
        if part["name"] in names:
            raise StereofxError(f"manifest part name {part['name']!r} is used twice")
        names.add(part["name"])
        items = part.get("items")
        if not isinstance(items, list) or not items:
            raise StereofxError(f"manifest part {part['name']!r} needs a non-empty 'items' list")
        out_items, ids = [], set()
        for ii, item in enumerate(items):
            where = f"part {part['name']!r} item {ii}"
            if not isinstance(item, dict):
                raise StereofxError(f"{where} must be an object")
            iid = str(item.get("id", ii))
            if iid in ids:
                raise StereofxError(f"{where}: id {iid!r} is used twice")
            ids.add(iid)
            if "conditions" in item:
                conds = item["conditions"]
                if not isinstance(conds, dict):
                    raise StereofxError(f"{where}: 'conditions' must map labels to image paths")
            elif "pair" in item:
                pair = item["pair"]
                if not isinstance(pair, list) or not all(isinstance(e, dict) and "image" in e and "label" in e
                                                         for e in pair):
                    raise StereofxError(f"{where}: 'pair' must be a list of {{image, label}}")
                conds = {e["label"]: e["image"] for e in pair}
                if len(conds) != len(pair):
                    raise StereofxError(f"{where}: labels in 'pair' must differ")
            else:
                raise StereofxError(f"{where} needs 'conditions' or 'pair'")
            if len(conds) < 2:
                raise StereofxError(f"{where} needs at least two conditions, got {len(conds)}")
            clean = {}
            for label, img in conds.items():
                if not isinstance(label, str) or not label or label in ("original", "degraded") or len(label) > 64:
                    raise StereofxError(f"{where}: condition label {label!r} must be a short non-empty string "
                                        "other than 'original'/'degraded'")
                clean[label] = _safe_rel(img, f"{where} image of {label!r}")
            out_items.append({"id": iid, "conditions": clean})
        out_parts.append({"name": part["name"], "items": out_items})
    m["parts"] = out_parts
    if m["method"] is not None:
        if not all(m["method"] in it["conditions"] for p in out_parts for it in p["items"]):
            raise StereofxError(f"manifest 'method' {m['method']!r} must be a condition of every item")
    return m


def design_key(manifest: dict) -> str:
    """SHA-256 of the canonical manifest: a database is bound to one design."""
    # a design without viewing rules keeps the key it had before the option existed
    m = {k: v for k, v in manifest.items() if not (k == "viewing" and not v)}
    return hashlib.sha256(json.dumps(m, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def load_study(path: str | Path, *, check_images: bool = True) -> Study:
    """Read and validate ``STUDY_DIR/study.json``.

    Parameters
    ----------
    path : str or Path
        The study folder.
    check_images : bool, keyword-only
        Check that every image (and consent/instruction page) exists.
    """
    path = Path(path)
    f = path / MANIFEST
    if not f.is_file():
        raise StereofxError(f"study folder {path} has no {MANIFEST}")
    try:
        raw = json.loads(f.read_text(encoding="utf-8"))
    except json.JSONDecodeError as exc:
        raise StereofxError(f"{f} is not valid JSON: {exc}") from None
    m = normalise_manifest(raw)
    if check_images:
        missing = [p for p in _all_files(m) if not (path / p).is_file()]
        if missing:
            raise StereofxError(f"study {path}: {len(missing)} file(s) missing, e.g. {missing[:3]}")
        bad = [p for p in _image_files(m) if not p.lower().endswith(IMAGE_SUFFIXES)]
        if bad:
            raise StereofxError(f"study {path}: images must be {'/'.join(IMAGE_SUFFIXES)}, got {bad[:3]}")
    return Study(path=path, manifest=m, key=design_key(m))


def _image_files(m: dict) -> list[str]:
    return [img for p in m["parts"] for it in p["items"] for img in it["conditions"].values()]


def _all_files(m: dict) -> list[str]:
    extra = ([m["consent"]] if m["consent"] else []) + list(m["instructions"])
    return _image_files(m) + extra


def write_manifest(study_dir: str | Path, manifest: dict) -> Path:
    """Validate and write ``study.json`` atomically; returns its path."""
    from reference.io import write_json

    m = normalise_manifest(manifest)
    out = Path(study_dir) / MANIFEST
    write_json(out, {k: v for k, v in m.items()})
    return out


def catch_image_path(part: str, item: str) -> str:
    """Relative path of the degraded copy used by catch trials for (part, item)."""
    safe = "".join(c if c.isalnum() or c in "-_" else "_" for c in f"{part}__{item}")
    return f"{CATCH_DIR}/{safe}.png"


def catch_source(study_or_manifest, part: dict, item: dict) -> tuple[str, str]:
    """(condition, image) a catch trial of ``item`` degrades: the method's image or the first."""
    m = study_or_manifest.manifest if isinstance(study_or_manifest, Study) else study_or_manifest
    cond = m["method"] if m["method"] in item["conditions"] else next(iter(item["conditions"]))
    return cond, item["conditions"][cond]


def prepare_catch_images(study: Study, *, seed: int = 0) -> list[Path]:
    """Write the degraded copies catch trials need (heavy blur plus noise), if missing.

    The copy is made obviously worse so that choosing it flags an inattentive participant.
    Returns the paths written.
    """
    if study.manifest["catch_trials"] == 0:
        return []
    from scipy.ndimage import gaussian_filter

    from reference.io import read_image, write_image

    written = []
    rng = np.random.default_rng(seed)
    for part in study.parts:
        for item in part["items"]:
            dst = study.path / catch_image_path(part["name"], item["id"])
            if dst.is_file():
                continue
            _, src = catch_source(study, part, item)
            img = read_image(study.path / src)
            sigma = max(img.shape[:2]) / 60.0
            blurred = gaussian_filter(img, sigma=(sigma, sigma, 0))
            noisy = blurred + rng.normal(0.0, 0.08, size=img.shape).astype(np.float32)
            dst.parent.mkdir(parents=True, exist_ok=True)
            write_image(dst, np.clip(noisy, 0.0, 1.0).astype(np.float32))
            written.append(dst)
    return written


def trial_plan(study: Study | dict, *, seed: int) -> list[dict]:
    """The ordered trials of one participant, a pure function of the design and ``seed``.

    Parameters
    ----------
    study : Study or dict
        The study (or a normalised manifest).
    seed : int
        The participant's stored randomisation seed.

    Returns
    -------
    list of dict
        Each trial: ``index``, ``part``, ``item``, ``kind`` (``main`` | ``catch`` | ``repeat``),
        ``left`` and ``right`` (each ``{"cond", "image"}``, image relative to the study folder).
        Within each part the main trials come in random order (``randomize_order``), catch
        trials at random positions among them, then the repeats with sides swapped.
    """
    m = study.manifest if isinstance(study, Study) else study
    rng = np.random.default_rng(int(seed))
    part_order = list(range(len(m["parts"])))
    if m["shuffle_parts"]:
        part_order = list(rng.permutation(len(part_order)))
    trials: list[dict] = []
    for pi in part_order:
        part = m["parts"][pi]
        main = []
        for item in part["items"]:
            for a, b in itertools.combinations(item["conditions"], 2):
                main.append((item, a, b))
        if m["randomize_order"]:
            main = [main[i] for i in rng.permutation(len(main))]
        shown = []
        for item, a, b in main:
            if m["randomize_sides"] and rng.random() < 0.5:
                a, b = b, a
            shown.append({"part": part["name"], "item": item["id"], "kind": "main",
                          "left": {"cond": a, "image": item["conditions"][a]},
                          "right": {"cond": b, "image": item["conditions"][b]}})
        n_rep = min(m["repeats"], len(shown))
        rep_idx = sorted(rng.choice(len(shown), size=n_rep, replace=False)) if n_rep else []
        repeats = [{**shown[i], "kind": "repeat", "left": shown[i]["right"], "right": shown[i]["left"]}
                   for i in rep_idx]
        if m["randomize_order"] and repeats:
            repeats = [repeats[i] for i in rng.permutation(len(repeats))]
        catches = []
        for _ in range(m["catch_trials"]):
            item = part["items"][int(rng.integers(len(part["items"])))]
            cond, img = catch_source(m, part, item)
            good = {"cond": "original", "image": img}
            bad = {"cond": "degraded", "image": catch_image_path(part["name"], item["id"])}
            left, right = (good, bad) if rng.random() < 0.5 else (bad, good)
            catches.append({"part": part["name"], "item": f"catch:{item['id']}", "kind": "catch",
                            "left": left, "right": right})
        seq = list(shown)
        for c in catches:
            seq.insert(int(rng.integers(len(seq) + 1)), c)
        trials.extend(seq + repeats)
    for i, t in enumerate(trials):
        t["index"] = i
    return trials


def thesis_manifest(parts: dict[str, list[tuple[str, str]]], *, method: str = "ours",
                    baseline: str = "baseline", **options) -> dict:
    """A manifest with the thesis' defaults from ``{part: [(method_image, baseline_image), ...]}``."""
    return normalise_manifest({
        "title": "Depth-aware photo effects: a 2AFC study",
        "question": THESIS_QUESTION,
        "method": method,
        "parts": [{"name": name, "items": [{"id": str(i), "conditions": {method: a, baseline: b}}
                                           for i, (a, b) in enumerate(pairs)]}
                  for name, pairs in parts.items()],
        **options,
    })
