# shellcheck shell=bash
# Creates or updates the project's virtual environment in .venv, then returns.
# Sourced by ./latency-lab and ./run-tests; usage: ensure_venv EXTRAS (e.g. "" or "dev").
#
# The environment is rebuilt only when pyproject.toml or the requested extras change: a stamp
# file in .venv records the hash of both, so a second run starts at once.

ensure_venv() {
    local extras="$1"
    local root
    root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
    local venv="$root/.venv"
    local py="${LATENCY_LAB_PYTHON:-}"

    if [ -z "$py" ]; then
        for cand in python3.13 python3.12 python3.11 python3; do
            if command -v "$cand" >/dev/null 2>&1 &&
                "$cand" -c 'import sys; sys.exit(0 if sys.version_info >= (3, 11) else 1)' 2>/dev/null; then
                py="$cand"
                break
            fi
        done
    fi
    if [ -z "$py" ]; then
        echo "latency-lab: error: Python 3.11 or later is required (set LATENCY_LAB_PYTHON to one)" >&2
        return 2
    fi

    if [ ! -x "$venv/bin/python" ]; then
        echo "latency-lab: creating the virtual environment in $venv" >&2
        if ! "$py" -m venv "$venv"; then
            echo "latency-lab: error: '$py -m venv' failed; on Debian install python3-venv" >&2
            return 2
        fi
    fi

    # The stamp covers pyproject.toml, the extras and the set of top-level packages (an
    # editable install maps packages by name, so a new package needs a reinstall).
    _stamp() {
        (cat "$root/pyproject.toml"; echo "extras=$1"; cd "$root" && ls -d ./*/__init__.py) |
            sha256sum | cut -d' ' -f1
    }
    local want have=""
    want="$(_stamp "$extras")"
    [ -f "$venv/.latency-lab-stamp" ] && have="$(cat "$venv/.latency-lab-stamp")"
    if [ "$want" != "$have" ]; then
        # A stamp for a superset of extras also satisfies a request for fewer.
        if [ -z "$extras" ] && [ -f "$venv/.latency-lab-stamp-dev" ] &&
            [ "$(cat "$venv/.latency-lab-stamp-dev")" = "$(_stamp dev)" ]; then
            return 0
        fi
        echo "latency-lab: installing the project into $venv${extras:+ (extras: $extras)}" >&2
        local spec="$root"
        [ -n "$extras" ] && spec="$root[$extras]"
        if ! "$venv/bin/python" -m pip install --quiet --disable-pip-version-check -e "$spec"; then
            echo "latency-lab: error: installing the project into $venv failed (see pip's output above)" >&2
            return 1
        fi
        echo "$want" >"$venv/.latency-lab-stamp"
        [ "$extras" = "dev" ] && echo "$want" >"$venv/.latency-lab-stamp-dev"
    fi
    return 0
}
