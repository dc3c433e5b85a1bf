# shellcheck shell=bash
# Creates or updates the project's virtual environment in .venv, then returns.
# Sourced by ./latency-lab and ./run-tests; usage: ensure_venv EXTRAS ("app" or "dev").
#
# One environment serves both commands. The extras form a chain: "" < app < dev (dev holds
# app's extras and the test tools). The stamp .venv/.latency-lab-stamp records the hash of
# pyproject.toml and the package list, and the extras installed. A request is satisfied when
# the hash matches and the installed extras include the requested ones, so alternating
# ./run-tests and ./latency-lab installs nothing. When the hash changes, the environment is
# updated with the larger of the installed and the requested extras.

_extras_rank() {
    case "$1" in
        "") echo 0 ;;
        app) echo 1 ;;
        dev) echo 2 ;;
        *) echo 3 ;;  # an unknown extra: always install it
    esac
}

# Echoes pip's "Collecting" and "Successfully installed" lines to stderr, numbered, as they come.
_pip_progress() {
    local line n=0
    while IFS= read -r line; do
        case "$line" in
            Collecting*) n=$((n + 1)); printf '  pip [%d] %.140s\n' "$n" "$line" >&2 ;;
            "Installing collected packages"*) printf '  pip: %.150s\n' "$line" >&2 ;;
            "Successfully installed"*) printf '  pip: done\n' >&2 ;;
        esac
    done
    return 0
}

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

    # The hash covers pyproject.toml and the set of top-level packages (an editable install
    # maps packages by name, so a new package needs a reinstall).
    local want have="" have_extras=""
    want="$( (cat "$root/pyproject.toml"; cd "$root" && ls -d ./*/__init__.py) |
        sha256sum | cut -d' ' -f1)"
    if [ -f "$venv/.latency-lab-stamp" ]; then
        have="$(sed -n 1p "$venv/.latency-lab-stamp")"
        have_extras="$(sed -n 2p "$venv/.latency-lab-stamp")"
        have_extras="${have_extras#extras=}"
    fi
    local want_rank have_rank
    want_rank="$(_extras_rank "$extras")"
    have_rank="$(_extras_rank "$have_extras")"
    if [ "$want" = "$have" ] && [ "$have_rank" -ge "$want_rank" ] && [ "$want_rank" -lt 3 ]; then
        return 0
    fi
    # Install the larger of what is there and what is asked for (one environment for both).
    local install="$extras"
    if [ -n "$have" ] && [ "$have_rank" -gt "$want_rank" ] && [ "$have_rank" -lt 3 ]; then
        install="$have_extras"
    fi
    local spec="$root"
    [ -n "$install" ] && spec="$root[$install]"
    if [ -z "$have" ]; then
        echo "latency-lab: first run: installing the project and its dependencies into $venv" \
            "${install:+(extras: $install) }(a few minutes; later runs start at once)" >&2
    else
        echo "latency-lab: updating $venv${install:+ (extras: $install)}: pyproject.toml or the packages changed" >&2
    fi
    # pip's own lines show progress as they come: one per package collected, then the
    # install; its whole output is shown only when it fails.
    local log
    log="$(mktemp)"
    if ! "$venv/bin/python" -m pip install --disable-pip-version-check --progress-bar off \
        -e "$spec" 2>&1 </dev/null | tee "$log" | _pip_progress; then
        grep -v '^WARNING: Location' "$log" >&2 || true
        rm -f "$log"
        echo "latency-lab: error: installing the project into $venv failed (see pip's output above)" >&2
        return 1
    fi
    rm -f "$log"
    printf '%s\nextras=%s\n' "$want" "$install" >"$venv/.latency-lab-stamp"
    return 0
}
