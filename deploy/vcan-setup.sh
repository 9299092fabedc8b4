#!/usr/bin/env bash
# Creates virtual CAN FD interfaces for replay and tests on a host whose kernel has vcan:
#   sudo deploy/vcan-setup.sh [vcan0 vcan1]
set -euo pipefail
ifaces=("$@"); [ ${#ifaces[@]} -gt 0 ] || ifaces=(vcan0 vcan1)
modprobe vcan
for i in "${ifaces[@]}"; do
  ip link show "$i" >/dev/null 2>&1 || ip link add dev "$i" type vcan
  ip link set "$i" mtu 72   # CAN FD
  ip link set "$i" up
  echo "$i up (CAN FD)"
done
