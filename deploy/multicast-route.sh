#!/bin/sh
# Route LCM's multicast range on one interface (what cabletow-multicast-route.service runs).
#   multicast-route.sh add|del|status [IFACE]
# IFACE defaults to $CABLETOW_LCM_IFACE, then lo. On lo (single host, LCM ttl=0) this is
#   ip link set lo multicast on; ip route replace 224.0.0.0/4 dev lo
# between the robots IFACE is the Wi-Fi interface (e.g. wlan0). `add` waits up to
# $CABLETOW_IFACE_WAIT seconds (default 30) for the interface to appear, is idempotent, and
# `del` does not fail when the route is already gone. DRY_RUN=1 prints the commands only.
set -eu

GROUP=224.0.0.0/4
action=${1:-add}
iface=${2:-${CABLETOW_LCM_IFACE:-lo}}
wait_s=${CABLETOW_IFACE_WAIT:-30}

run() {
    echo "+ $*"
    if [ "${DRY_RUN:-0}" != 1 ]; then "$@"; fi
}

wait_for_iface() {
    i=0
    while [ ! -e "/sys/class/net/$iface" ]; do
        if [ "$i" -ge "$wait_s" ]; then
            echo "multicast-route: interface $iface not found after ${wait_s}s" >&2
            exit 1
        fi
        [ "$i" -eq 0 ] && echo "multicast-route: waiting for interface $iface"
        i=$((i + 1))
        sleep 1
    done
}

case "$action" in
    add)
        [ "${DRY_RUN:-0}" = 1 ] || wait_for_iface
        run ip link set "$iface" multicast on
        [ "$iface" = lo ] && run ip link set lo up
        run ip route replace "$GROUP" dev "$iface"
        echo "multicast-route: $GROUP via $iface"
        ;;
    del)
        if [ "${DRY_RUN:-0}" = 1 ] || ip route show "$GROUP" dev "$iface" 2>/dev/null | grep -q .; then
            run ip route del "$GROUP" dev "$iface"
        fi
        ;;
    status)
        ip route show "$GROUP"
        ;;
    *)
        echo "usage: $0 add|del|status [IFACE]" >&2
        exit 2
        ;;
esac
