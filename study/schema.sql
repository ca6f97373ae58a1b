-- stereofx study kit: the one schema, shared by SQLite and PostgreSQL.
-- Types are chosen so both engines accept them unchanged (SQLite maps them by affinity).
-- No personal data: a participation is keyed by a token, a keyed hash of a Prolific ID,
-- or a random key for open links; no IP address, user agent or name is ever stored.

CREATE TABLE IF NOT EXISTS meta (
    key   TEXT PRIMARY KEY,
    value TEXT NOT NULL
);

-- Invitation tokens (access = "tokens"): one participation each.
CREATE TABLE IF NOT EXISTS tokens (
    token      TEXT PRIMARY KEY,
    created_at TEXT NOT NULL
);

CREATE TABLE IF NOT EXISTS participants (
    id          TEXT PRIMARY KEY,          -- session id: random, the browser's capability
    access_key  TEXT NOT NULL UNIQUE,      -- token / hashed Prolific ID / random: one participation each
    seed        BIGINT NOT NULL,           -- randomisation seed of this participant's trial plan
    n_trials    INTEGER NOT NULL,
    started_at  TEXT NOT NULL,
    finished_at TEXT
);

CREATE TABLE IF NOT EXISTS responses (
    participant_id TEXT NOT NULL REFERENCES participants (id),
    trial_index    INTEGER NOT NULL,
    part           TEXT NOT NULL,
    item           TEXT NOT NULL,
    kind           TEXT NOT NULL CHECK (kind IN ('main', 'catch', 'repeat')),
    left_cond      TEXT NOT NULL,
    right_cond     TEXT NOT NULL,
    chosen_side    TEXT NOT NULL CHECK (chosen_side IN ('left', 'right')),
    chosen_cond    TEXT NOT NULL,
    rt_ms          DOUBLE PRECISION NOT NULL,
    received_at    TEXT NOT NULL,
    PRIMARY KEY (participant_id, trial_index)
);

CREATE INDEX IF NOT EXISTS responses_item ON responses (part, item);

-- Viewing conditions a participant's browser reported at the start (no user-agent string:
-- the browser's family and major version only).
CREATE TABLE IF NOT EXISTS viewing (
    participant_id     TEXT PRIMARY KEY REFERENCES participants (id),
    screen_width_px    INTEGER NOT NULL,
    screen_height_px   INTEGER NOT NULL,
    device_pixel_ratio DOUBLE PRECISION NOT NULL,
    viewport_width_px  INTEGER NOT NULL,
    viewport_height_px INTEGER NOT NULL,
    input              TEXT NOT NULL,
    browser            TEXT NOT NULL
);

-- Starts refused by the study's viewing rules: no identifier, so a token stays unused.
CREATE TABLE IF NOT EXISTS exclusions (
    id                 TEXT PRIMARY KEY,
    reason             TEXT NOT NULL,
    screen_width_px    INTEGER,
    screen_height_px   INTEGER,
    device_pixel_ratio DOUBLE PRECISION,
    viewport_width_px  INTEGER,
    viewport_height_px INTEGER,
    input              TEXT,
    browser            TEXT,
    recorded_at        TEXT NOT NULL
);

-- Participants who left on purpose (declined the consent page, withdrew): "returned".
CREATE TABLE IF NOT EXISTS returns (
    participant_id TEXT PRIMARY KEY REFERENCES participants (id),
    reason         TEXT NOT NULL,
    returned_at    TEXT NOT NULL
);
