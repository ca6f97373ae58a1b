"""Simulated observers that answer a served study over HTTP, driven by one image metric.

``stereofx study simulate STUDY_URL --observer METRIC --participants N`` pilots a study before
real people take part: each simulated participant starts a session like a browser, downloads
the images of its trials (by their opaque ids), recognises each by its SHA-256 in the study's
``scores.json`` (:mod:`study.metrics`) and answers with a Thurstone (probit) choice rule::

    P(choose left) = Φ((q_left − q_right) / (noise · s))

where ``q`` is the metric's quality of the image (higher = better; see
:func:`study.metrics.quality`) and ``s`` the median absolute difference of ``q`` between the
images of the item (over its pairs), so ``noise`` is stated in units of the item's typical
difference under that metric (0 = a deterministic observer; 1 = a typical difference is seen
84 % of the time). Per item because metric differences of different scenes are not on one scale. Images the scores do not know (the degraded copy of a catch trial)
count as worst. Response times are log-normal around 1.5 s. Only loopback addresses are
accepted, and every run is bounded in participants, requests and seconds.
"""

from __future__ import annotations

import hashlib
import time
from urllib.parse import urlsplit

import numpy as np
from scipy import stats

from reference.errors import StereofxError

LOOPBACK = ("127.0.0.1", "localhost", "::1")
#: what a simulated participant reports as its viewing conditions (a desktop monitor)
SIMULATED_VIEWING = {"screen_width_px": 1920, "screen_height_px": 1080, "device_pixel_ratio": 1.0,
                     "viewport_width_px": 1600, "viewport_height_px": 900, "input": "mouse", "browser": "simulated"}


class MetricObserver:
    """The choice rule of one simulated observer (see module docstring).

    Parameters
    ----------
    scores : DataFrame
        :func:`study.metrics.read_scores` of the study.
    metric : str
        One of :data:`study.metrics.METRICS`.
    noise : float
        Decision noise in units of the item's median absolute quality difference (≥ 0).
    rng : Generator, int or None
    """

    def __init__(self, scores, metric: str, *, noise: float = 0.5, rng=None):
        from study.metrics import METRICS, quality

        if metric not in METRICS or metric not in scores.columns:
            raise StereofxError(f"--observer must be a scored metric: {', '.join(m for m in METRICS if m in scores.columns)}; "
                                f"got {metric!r}")
        if not np.isfinite(noise) or noise < 0:
            raise StereofxError(f"--noise must be a number >= 0, got {noise}")
        self.metric, self.noise = metric, float(noise)
        self.rng = np.random.default_rng(rng)
        q = quality(scores[metric].to_numpy(), metric)
        keys = list(zip(scores["part"], scores["item"].astype(str)))
        spread = {}
        for k in set(keys):
            v = q[[i for i, kk in enumerate(keys) if kk == k]]
            d = np.abs(v[:, None] - v[None, :])[np.triu_indices(v.size, 1)]
            med = float(np.median(d)) if d.size else 0.0
            spread[k] = med if med > 0 else (float(d.max()) if d.size and d.max() > 0 else 1.0)
        self.by_hash = {h: (q[i], spread[k]) for i, (h, k) in enumerate(zip(scores["sha256"], keys))}

    def known(self, digest: str) -> bool:
        return digest in self.by_hash

    def p_left(self, left_digest: str, right_digest: str) -> float:
        """Probability of choosing the left image."""
        l, r = self.by_hash.get(left_digest), self.by_hash.get(right_digest)
        if l is None and r is None:
            return 0.5
        if l is None or r is None:  # an unscored image (a catch trial's degraded copy) is the worse one
            return 0.0 if l is None else 1.0
        s = max(l[1], r[1])
        if self.noise == 0 or s == 0:
            return 0.5 if l[0] == r[0] else float(l[0] > r[0])
        return float(stats.norm.cdf((l[0] - r[0]) / (self.noise * s)))

    def choose(self, left_digest: str, right_digest: str) -> str:
        return "left" if self.rng.random() < self.p_left(left_digest, right_digest) else "right"

    def rt_ms(self) -> float:
        return float(self.rng.lognormal(np.log(1500.0), 0.35))


def check_loopback(url: str) -> str:
    """``url`` without a trailing slash, refused unless it names a loopback host over http."""
    u = urlsplit(url)
    if u.scheme != "http" or u.hostname not in LOOPBACK:
        raise StereofxError(f"STUDY_URL must be http:// on a loopback address ({', '.join(LOOPBACK)}); got {url!r}")
    return f"http://{u.netloc}"


def simulate(url: str, scores, *, observer: str, participants: int, noise: float = 0.5, seed=0,
             max_seconds: float = 600.0, max_requests: int = 200_000, viewing: dict | None = None,
             client=None) -> dict:
    """Answer a served study with ``participants`` metric-driven observers.

    Parameters
    ----------
    url : str
        The study server (loopback only), e.g. ``http://127.0.0.1:8000``.
    scores : DataFrame
        :func:`study.metrics.read_scores` of the served study.
    observer, noise
        See :class:`MetricObserver`.
    participants : int
        In [1, 10000].
    max_seconds, max_requests
        Hard bounds; exceeding either stops with an error naming it.
    viewing : dict, optional
        Viewing conditions each participant reports (default :data:`SIMULATED_VIEWING`).

    Returns
    -------
    dict
        ``participants`` (finished), ``answers``, ``requests``, ``seconds``, ``refused`` (session
        starts the server refused, e.g. by viewing-condition rules).
    """
    import httpx

    base = check_loopback(url)
    if not 1 <= int(participants) <= 10000:
        raise StereofxError(f"--participants must be in [1, 10000], got {participants}")
    obs = MetricObserver(scores, observer, noise=noise, rng=seed)
    t0 = time.monotonic()
    counter = {"requests": 0}
    own = client is None
    client = client or httpx.Client(timeout=30.0)
    digests: dict[str, str] = {}

    def call(method, path, **kw):
        if counter["requests"] >= max_requests:
            raise StereofxError(f"simulate stopped: more than {max_requests} requests")
        if time.monotonic() - t0 > max_seconds:
            raise StereofxError(f"simulate stopped: more than {max_seconds:g} s")
        counter["requests"] += 1
        try:
            return client.request(method, base + path, **kw)
        except httpx.HTTPError as exc:
            raise StereofxError(f"study server at {base} did not answer {method} {path}: {exc}") from None

    def digest(path):
        if path not in digests:
            r = call("GET", path)
            if r.status_code != 200:
                raise StereofxError(f"GET {path} answered {r.status_code}")
            digests[path] = hashlib.sha256(r.content).hexdigest()
        return digests[path]

    try:
        cfg = call("GET", "/api/study")
        if cfg.status_code != 200:
            raise StereofxError(f"{base}/api/study answered {cfg.status_code}; is it a stereofx study server?")
        access = cfg.json().get("access")
        if access == "tokens":
            raise StereofxError("the study needs invitation tokens; simulate open or Prolific studies "
                                "(or a copy of the study with \"access\": \"open\")")
        finished = answers = refused = 0
        for p in range(int(participants)):
            body = {"viewing": dict(viewing or SIMULATED_VIEWING)}
            if access == "prolific":
                body["prolific_pid"] = f"SIM{int(seed) if isinstance(seed, (int, np.integer)) else 0}x{p}"
            r = call("POST", "/api/sessions", json=body)
            if r.status_code != 201:
                refused += 1
                continue
            state = r.json()
            sid = state["session"]
            for t in state["trials"][state["next_index"]:]:
                side = obs.choose(digest(t["left"]), digest(t["right"]))
                a = call("POST", f"/api/sessions/{sid}/responses",
                         json={"index": t["index"], "side": side, "rt_ms": round(obs.rt_ms(), 1)})
                if a.status_code != 200:
                    raise StereofxError(f"answer {t['index']} of participant {p} refused ({a.status_code}): "
                                        f"{a.text[:200]}")
                answers += 1
            finished += 1
    finally:
        if own:
            client.close()
    return {"participants": finished, "answers": answers, "requests": counter["requests"],
            "seconds": time.monotonic() - t0, "refused": refused}
