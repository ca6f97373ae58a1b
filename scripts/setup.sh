#!/usr/bin/env bash
# Idempotent set-up for a fresh machine: Debian packages, a virtual environment with
# stereofx installed in editable mode, and the study front end's npm packages.
# Safe to run again (it skips what is done), as `bash scripts/setup.sh`, and safe to source
# (`source scripts/setup.sh`, as scripts/test.sh and scripts/bench.sh do): when sourced, the
# installation runs in a child bash, so its `set -euo pipefail` and `cd` stay there, and
# only PATH and DRJIT_LIBLLVM_PATH are set in the sourcing shell.

if [ -n "${BASH_SOURCE[0]:-}" ] && [ "${BASH_SOURCE[0]}" != "$0" ]; then
  # --- sourced: install in a child process, then set the environment here.
  _sfx_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
  if bash "$_sfx_root/scripts/setup.sh"; then
    _sfx_llvm="$(ls /usr/lib/x86_64-linux-gnu/libLLVM-19.so* /usr/lib/*/libLLVM-19.so* /usr/lib/llvm-19/lib/libLLVM*.so* 2>/dev/null | head -n 1 || true)"
    if [ -n "$_sfx_llvm" ]; then export DRJIT_LIBLLVM_PATH="$_sfx_llvm"; fi
    case ":$PATH:" in
      *":$_sfx_root/.venv/bin:"*) ;;
      *) export PATH="$_sfx_root/.venv/bin:$PATH" ;;
    esac
    unset _sfx_root _sfx_llvm
    return 0
  else
    _sfx_rc=$?
    printf '[setup] failed (exit %s); your shell is unchanged\n' "$_sfx_rc" >&2
    unset _sfx_root
    return "$_sfx_rc"
  fi
fi

# --- run as a program: the installation itself.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"

say() { printf '[setup] %s\n' "$*" >&2; }

# --- Debian packages: LLVM >= 16 for Mitsuba's LLVM variants, Chromium for browser tests,
# PostgreSQL for the study server's multi-process back end, Node/npm for the study front end.
apt_pkgs=(libllvm19 chromium postgresql nodejs npm)
missing=()
for p in "${apt_pkgs[@]}"; do
  dpkg -s "$p" >/dev/null 2>&1 || missing+=("$p")
done
# node/npm may come from outside Debian (already on PATH): then don't ask apt for them.
if command -v node >/dev/null 2>&1; then missing=("${missing[@]/nodejs}"); fi
if command -v npm >/dev/null 2>&1; then missing=("${missing[@]/npm}"); fi
read -r -a missing <<< "${missing[*]:-}"
if [ "${#missing[@]}" -gt 0 ]; then
  if [ "$(id -u)" -ne 0 ]; then SUDO=sudo; else SUDO=; fi
  say "installing Debian packages: ${missing[*]}"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${missing[@]}" >/dev/null
fi

# --- Python virtual environment (re-installed when pyproject.toml changes)
py="${PYTHON:-python3}"
if [ ! -x .venv/bin/python ]; then
  say "creating .venv"
  "$py" -m venv .venv
fi
stamp=.venv/.stereofx-setup-stamp
want="$(sha256sum pyproject.toml | cut -c1-16)"
if [ "$(cat "$stamp" 2>/dev/null)" != "$want" ]; then
  say "installing stereofx and its dependencies into .venv (first run takes a few minutes)"
  .venv/bin/python -m pip install -q --upgrade pip
  .venv/bin/python -m pip install -q -e '.[dev]'
  echo "$want" > "$stamp"
fi

# --- study front end (jsPsych bundled offline)
if [ -f study/web/package.json ]; then
  if [ ! -d study/web/node_modules ] || [ study/web/package-lock.json -nt study/web/node_modules ]; then
    say "installing the study front end's npm packages"
    (cd study/web && npm ci --no-audit --no-fund --loglevel=error >/dev/null)
    touch study/web/node_modules
  fi
  # rebuild only when a source is newer than the bundle: a rebuild empties dist/ for a moment,
  # which a study server running meanwhile (tests, a live study) would see as missing files
  if [ -f study/web/build.mjs ]; then
    bundle=study/web/dist/study.js
    if [ ! -f "$bundle" ] || [ -n "$(find study/web/src study/web/build.mjs study/web/package-lock.json -newer "$bundle" -print -quit 2>/dev/null)" ]; then
      (cd study/web && node build.mjs >/dev/null)
    fi
  fi
fi
