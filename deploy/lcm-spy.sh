#!/bin/sh
# lcm-spy on a robot (or the simulation host), decoding every cabletow channel: the installed
# `cabletow spy` (builds the LCM types jar once, cached in ~/.cache/cabletow, then runs the lcm
# wheel's lcm-spy with it). Listens on LCM_DEFAULT_URL from /etc/cabletow/cabletow.env unless
# it is set already or --lcm-url is given. Needs Java (java, javac) and a display: run it with
# `ssh -X` from a laptop, or on the laptop itself with the laptop's route and URL (ttl=1).
#   deploy/lcm-spy.sh [--build-only] [--rebuild] [--lcm-url URL]
set -eu

venv=${CABLETOW_VENV:-/opt/cabletow/venv}
env_file=${CABLETOW_ENV_FILE:-/etc/cabletow/cabletow.env}

if [ -z "${LCM_DEFAULT_URL:-}" ] && [ -r "$env_file" ]; then
    url=$(sed -n 's/^[[:space:]]*LCM_DEFAULT_URL=//p' "$env_file" | tail -n 1)
    [ -n "$url" ] && export LCM_DEFAULT_URL="$url"
fi

if [ -x "$venv/bin/cabletow" ]; then
    exec "$venv/bin/cabletow" spy "$@"
elif command -v cabletow >/dev/null 2>&1; then
    exec cabletow spy "$@"
fi
echo "lcm-spy.sh: no cabletow in $venv/bin or on PATH (set CABLETOW_VENV)" >&2
exit 1
