#!/bin/sh
# Install cabletow as systemd services on a robot computer or a simulation host.
#
#   deploy/install.sh [options] quadruped|quadrotor|sim
#
#   --root DIR       install into DIR as if it were / (staging, image building, tests): files go
#                    under DIR, the units still name the real paths (/opt/cabletow/...), no user
#                    is created and systemctl only makes the enable symlinks (systemctl --root)
#   --prefix DIR     install location (default /opt/cabletow); the venv is PREFIX/venv
#   --venv DIR       the venv (default PREFIX/venv)
#   --python EXE     interpreter to create the venv with (default python3, >= 3.11)
#   --pip-args ARGS  extra arguments for `pip install` (e.g. "--no-deps")
#   --no-venv        do not create the venv nor pip install (units and files only)
#   --rt | --no-rt   real-time scheduling and CPU pinning of the control loops (default: on for
#                    quadruped and quadrotor, off for sim); --no-rt installs
#                    cabletow@.service.d/90-no-realtime.conf
#   --link-key       create the robot link's key /etc/cabletow/link.key (32 random bytes, hex,
#                    mode 0600, root) if there is none; copy that file to the other computer
#                    (same path, same mode). Without it the links refuse to start.
#   --now            also start the target (only when systemd is running)
#   --dry-run        print what would be done and change nothing
#
# What it does: creates the system user `cabletow` (sysusers.d file + systemd-sysusers, or
# useradd); pip-installs this repository into the venv; copies the units to /etc/systemd/system and
# this deploy/ folder to PREFIX/deploy; installs /etc/cabletow/cabletow.env if absent (with
# CABLETOW_ROBOT_ID and CABLETOW_CLOCK for the target); systemctl daemon-reload; systemctl
# enable cabletow-TARGET.target. When systemd is not running (PID 1 is not systemd, e.g. in a
# container) it says so and only makes the enable symlinks.
set -eu

DEFAULT_PREFIX=/opt/cabletow
here=$(cd "$(dirname "$0")" && pwd)
source_dir=$(cd "$here/.." && pwd)

root=/
prefix=$DEFAULT_PREFIX
venv=
python=python3
pip_args=
with_venv=1
rt=
start_now=0
link_key=0
dry_run=0
target=

usage() { sed -n '2,/^set -eu/{/^set -eu/d;s/^# \{0,1\}//;p}' "$0"; }
die() { echo "install.sh: $*" >&2; exit 2; }

while [ $# -gt 0 ]; do
    case "$1" in
        --root) root=${2:?--root needs a directory}; shift ;;
        --root=*) root=${1#*=} ;;
        --prefix) prefix=${2:?--prefix needs a directory}; shift ;;
        --prefix=*) prefix=${1#*=} ;;
        --venv) venv=${2:?--venv needs a directory}; shift ;;
        --venv=*) venv=${1#*=} ;;
        --python) python=${2:?--python needs an interpreter}; shift ;;
        --python=*) python=${1#*=} ;;
        --pip-args) pip_args=${2?--pip-args needs a value}; shift ;;
        --pip-args=*) pip_args=${1#*=} ;;
        --no-venv) with_venv=0 ;;
        --rt) rt=1 ;;
        --no-rt) rt=0 ;;
        --now) start_now=1 ;;
        --link-key) link_key=1 ;;
        --dry-run|-n) dry_run=1 ;;
        -h|--help) usage; exit 0 ;;
        -*) die "unknown option $1 (see --help)" ;;
        *) [ -z "$target" ] || die "one target only"; target=$1 ;;
    esac
    shift
done

case "$target" in
    quadruped|quadrotor) clock=host; [ -n "$rt" ] || rt=1 ;;
    sim) clock=sim; [ -n "$rt" ] || rt=0 ;;
    "") usage >&2; die "which target? quadruped, quadrotor or sim" ;;
    *) die "unknown target '$target' (quadruped, quadrotor or sim)" ;;
esac
case "$prefix" in /*) ;; *) die "--prefix must be absolute" ;; esac
[ -n "$venv" ] || venv=$prefix/venv
case "$venv" in /*) ;; *) die "--venv must be absolute" ;; esac
if [ "$root" != / ]; then
    [ "$dry_run" = 1 ] || mkdir -p "$root"
    root=$(cd "$root" 2>/dev/null && pwd || echo "$root")
fi
R=${root%/}            # prefix for every path written; "" for the real root

unit_dir=/etc/systemd/system
env_dir=/etc/cabletow
unit=cabletow-$target.target

say() { echo "install.sh: $*"; }
run() {
    echo "+ $*"
    [ "$dry_run" = 1 ] || "$@"
}
# put SRC DEST MODE: copy with the install paths substituted
put() {
    echo "+ install -m $3 $1 $2"
    [ "$dry_run" = 1 ] && return 0
    mkdir -p "$(dirname "$2")"
    sed -e "s|$DEFAULT_PREFIX/venv|$venv|g" -e "s|$DEFAULT_PREFIX/|$prefix/|g" "$1" > "$2.tmp"
    chmod "$3" "$2.tmp"
    mv -f "$2.tmp" "$2"
}

systemd_running() {
    [ "$R" = "" ] && [ -d /run/systemd/system ] && [ "$(cat /proc/1/comm 2>/dev/null)" = systemd ]
}

say "target $target (clock $clock, real-time $( [ "$rt" = 1 ] && echo on || echo off )), prefix $prefix, venv $venv, root $root$( [ "$dry_run" = 1 ] && echo ', DRY RUN' )"

# 1. The user the units run as.
put "$here/cabletow.sysusers" "$R/etc/sysusers.d/cabletow.conf" 0644
if [ "$R" != "" ]; then
    say "not creating user cabletow under --root (the image's systemd-sysusers does it at boot)"
elif id cabletow >/dev/null 2>&1; then
    say "user cabletow exists"
elif command -v systemd-sysusers >/dev/null 2>&1; then
    run systemd-sysusers /etc/sysusers.d/cabletow.conf
else
    run useradd --system --user-group --home-dir /var/lib/cabletow --no-create-home \
        --shell /usr/sbin/nologin --comment "cabletow robot stack" cabletow
    if getent group dialout >/dev/null 2>&1; then run usermod -a -G dialout cabletow; fi
fi

# 2. The package, in its own venv.
if [ "$with_venv" = 1 ]; then
    if [ -x "$R$venv/bin/python" ]; then
        say "venv $R$venv exists"
    else
        run "$python" -m venv "$R$venv"
    fi
    # shellcheck disable=SC2086  # pip_args is a list of words
    run "$R$venv/bin/python" -m pip install --quiet $pip_args "$source_dir"
    [ "$R" = "" ] || say "note: the venv under --root has $R$venv in its scripts' #! lines"
    # The units run as cabletow: its interpreter must be reachable by that user (a venv made from
    # a Python under /root, e.g. pyenv's, is not).
    if [ "$R" = "" ] && [ "$dry_run" != 1 ] && command -v runuser >/dev/null 2>&1; then
        if runuser -u cabletow -- "$venv/bin/cabletow" --help >/dev/null 2>&1; then
            say "user cabletow can run $venv/bin/cabletow"
        else
            say "WARNING: user cabletow cannot run $venv/bin/cabletow (is its Python under a private"
            say "         directory such as /root?); recreate the venv with --python /usr/bin/python3"
        fi
    fi
else
    say "skipping the venv (--no-venv): the units expect $venv/bin/cabletow"
fi

# 3. Scripts and docs (the multicast route unit runs PREFIX/deploy/multicast-route.sh).
for f in multicast-route.sh lcm-spy.sh install.sh; do
    put "$here/$f" "$R$prefix/deploy/$f" 0755
done
for f in README.md cabletow.env cabletow.sysusers optional/90-no-realtime.conf optional/80-sim-clock.conf; do
    [ -f "$here/$f" ] && put "$here/$f" "$R$prefix/deploy/$f" 0644
done

# 4. The units.
for f in "$here"/*.service "$here"/*.target; do
    put "$f" "$R$unit_dir/$(basename "$f")" 0644
done
for d in "$here"/cabletow@*.service.d; do
    for f in "$d"/*.conf; do
        put "$f" "$R$unit_dir/$(basename "$d")/$(basename "$f")" 0644
    done
done
dropins=$R$unit_dir/cabletow@.service.d
if [ "$rt" = 1 ]; then
    [ -e "$dropins/90-no-realtime.conf" ] && run rm -f "$dropins/90-no-realtime.conf"
else
    put "$here/optional/90-no-realtime.conf" "$dropins/90-no-realtime.conf" 0644
fi
if [ "$target" = sim ]; then
    put "$here/optional/80-sim-clock.conf" "$dropins/80-sim-clock.conf" 0644
elif [ -e "$dropins/80-sim-clock.conf" ]; then
    run rm -f "$dropins/80-sim-clock.conf"
fi

# 5. The environment file, only if there is none.
if [ -e "$R$env_dir/cabletow.env" ]; then
    say "keeping the existing $R$env_dir/cabletow.env"
else
    echo "+ install -m 0644 $here/cabletow.env $R$env_dir/cabletow.env (CABLETOW_ROBOT_ID=$target, CABLETOW_CLOCK=$clock)"
    if [ "$dry_run" != 1 ]; then
        mkdir -p "$R$env_dir"
        sed -e "s|^CABLETOW_ROBOT_ID=.*|CABLETOW_ROBOT_ID=$target|" \
            -e "s|^CABLETOW_CLOCK=.*|CABLETOW_CLOCK=$clock|" "$here/cabletow.env" > "$R$env_dir/cabletow.env"
        chmod 0644 "$R$env_dir/cabletow.env"
    fi
fi

# 6. The robot link's key (the same file on both computers; systemd hands it to the link with
#    LoadCredential=, so only root can read it).
key=$R$env_dir/link.key
if [ "$link_key" = 1 ]; then
    if [ -e "$key" ]; then
        say "keeping the existing $key"
    else
        echo "+ create $key (32 random bytes, hex, mode 0600)"
        if [ "$dry_run" != 1 ]; then
            mkdir -p "$R$env_dir"
            (umask 077 && od -An -tx1 -N32 /dev/urandom | tr -d ' \n' > "$key.tmp" && echo >> "$key.tmp")
            chmod 0600 "$key.tmp"
            mv -f "$key.tmp" "$key"
        fi
        say "copy $key to the other computer: scp -p $key root@PEER:$env_dir/link.key"
    fi
elif [ "$target" != sim ] && [ ! -e "$key" ]; then
    say "WARNING: no $key: the robot link will not start; create it with --link-key (once, then copy it)"
fi

# 7. systemd.
if systemd_running; then
    run systemctl daemon-reload
    if [ "$start_now" = 1 ]; then run systemctl enable --now "$unit"; else run systemctl enable "$unit"; fi
else
    if [ "$R" = "" ]; then
        say "systemd is not running (PID 1 is '$(cat /proc/1/comm 2>/dev/null || echo unknown)'): skipping systemctl daemon-reload/start; enabling $unit offline (symlinks only)"
    else
        say "--root: skipping systemctl daemon-reload/start; enabling $unit offline (symlinks only)"
    fi
    if command -v systemctl >/dev/null 2>&1; then
        run systemctl --root="$root" enable "$unit"
    else
        say "no systemctl here: linking by hand"
        run mkdir -p "$R$unit_dir/multi-user.target.wants"
        run ln -sf "$unit_dir/$unit" "$R$unit_dir/multi-user.target.wants/$unit"
    fi
    [ "$start_now" = 1 ] && say "--now ignored: systemd is not running"
fi
say "done. Start: systemctl start $unit   Watch: journalctl -f -u 'cabletow*'   Status: systemctl status $unit"
