#!/bin/sh
# The service unit for real. Run as a unit of systemd, PID 1 of the test VM
# (AXLEWATCH_VM_SYSTEMD=1 tests/vcan/vm.sh sh tests/vcan/systemd_unit.sh LOG BIN_DIR, as
# tests/systemd.rs does; BIN_DIR holds the built axlewatch and axlewatch-sim): installs the
# daemon as deploy/axlewatch.service's header says, starts it with systemctl (the only change:
# a drop-in naming vcan0, sending its log to a file and giving the stop more time: under
# QEMU's emulation the pipeline runs several times slower than real time, so draining what
# is queued at SIGTERM takes minutes, not the unit's 30 s), checks the process runs as the
# unprivileged user with no capabilities, no new privileges, a read-only system and a private
# /tmp, plays the rendered run LOG on vcan0, stops it, and reads the alarms from its journal.
set -u
repo=$(cd "$(dirname "$0")/../.." && pwd)
log=$1
bin_dir=$2
daemon_log=/run/axw-daemon.log
fail() {
  echo "systemd-unit: FAIL: $*"
  echo "--- systemctl status axlewatch"; systemctl --no-pager status axlewatch 2>&1 | tail -n 20
  echo "--- the daemon's log"; tail -n 30 "$daemon_log" 2>/dev/null
  exit 1
}
ok() { echo "systemd-unit: ok: $*"; }

useradd --system --no-create-home axlewatch || fail "useradd"
install -m 0755 "$bin_dir/axlewatch" /usr/bin/axlewatch || fail "install binary"
install -D -m 0644 "$repo/models/axlewatch-compact.onnx" /usr/share/axlewatch/axlewatch-compact.onnx
install -D -m 0644 "$repo/deploy/axlewatch.toml" /etc/axlewatch/axlewatch.toml
install -m 0644 "$repo/deploy/axlewatch.service" /etc/systemd/system/axlewatch.service
mkdir -p /etc/systemd/system/axlewatch.service.d
cat > /etc/systemd/system/axlewatch.service.d/test.conf <<EOF
[Service]
Environment=AXLEWATCH__CAN__INTERFACES=vcan0
StandardOutput=append:$daemon_log
StandardError=append:$daemon_log
TimeoutStopSec=900
EOF
systemctl daemon-reload || fail "daemon-reload"
systemctl start axlewatch || fail "systemctl start"

i=0
until grep -q "axlewatch running" "$daemon_log" 2>/dev/null; do
  i=$((i + 1))
  [ $i -le 600 ] || fail "not running after 300 s"
  systemctl -q is-active axlewatch || [ "$(systemctl show -p ActiveState --value axlewatch)" = activating ] \
    || fail "the unit is $(systemctl show -p ActiveState --value axlewatch)"
  sleep 0.5
done
ok "running after $((i / 2)) s"

pid=$(systemctl show -p MainPID --value axlewatch)
[ "$pid" -gt 0 ] 2>/dev/null || fail "no main PID"
uid=$(id -u axlewatch)
status=/proc/$pid/status
awk '/^Uid:/ {exit !($2 == u && $3 == u && $4 == u)}' u="$uid" "$status" || fail "not running as axlewatch: $(grep ^Uid: "$status")"
ok "runs as axlewatch (uid $uid)"
for c in CapInh CapPrm CapEff CapBnd CapAmb; do
  v=$(awk -v c="$c:" '$1 == c {print $2}' "$status")
  [ "$v" = 0000000000000000 ] || fail "$c is $v"
done
ok "no capabilities (inheritable, permitted, effective, bounding, ambient all 0)"
[ "$(awk '$1 == "NoNewPrivs:" {print $2}' "$status")" = 1 ] || fail "NoNewPrivs not set"
ok "no new privileges"
[ "$(awk '$1 == "Seccomp:" {print $2}' "$status")" = 2 ] || fail "no seccomp filter (RestrictAddressFamilies, SystemCallFilter)"
ok "seccomp filter on"
# The process's view of the file system: / read-only, /tmp its own, its state directory writable.
root_opts=$(awk '$5 == "/" {print $6}' "/proc/$pid/mountinfo" | tail -n 1)
case ",$root_opts," in *,ro,*) ok "/ is read-only for it ($root_opts)" ;; *) fail "/ is not read-only for it: $root_opts" ;; esac
tmp_src=$(awk '$5 == "/tmp" {print $4}' "/proc/$pid/mountinfo" | tail -n 1)
[ -n "$tmp_src" ] && [ "$tmp_src" != / ] || fail "no private /tmp (mount root '$tmp_src')"
ok "private /tmp (a bind of $tmp_src)"
[ "$(stat -c %U /var/lib/axlewatch)" = axlewatch ] || fail "/var/lib/axlewatch is not the service's"
[ "$(stat -c %U /run/axlewatch)" = axlewatch ] || fail "/run/axlewatch is not the service's"
perm=$(stat -c %a /run/axlewatch)
[ "$perm" = 750 ] || fail "/run/axlewatch is mode $perm"
[ -d /run/axlewatch/iceoryx2 ] || fail "no iceoryx2 root under /run/axlewatch"
ok "state under /var/lib/axlewatch, iceoryx2 under /run/axlewatch (mode $perm)"

"$bin_dir/axlewatch-sim" play "$log" --iface vcan0 || fail "play"
ok "played $log on vcan0"
sleep 2
t0=$(date +%s)
systemctl stop axlewatch || fail "systemctl stop"
result=$(systemctl show -p Result --value axlewatch)
code=$(systemctl show -p ExecMainStatus --value axlewatch)
[ "$result" = success ] && [ "$code" = 0 ] || fail "stopped with result $result, exit status $code"
ok "stopped on SIGTERM after $(($(date +%s) - t0)) s (queued windows drained): result $result, exit status $code"
alarms=$(/usr/bin/axlewatch alarms --db /var/lib/axlewatch/alarms.db --format json) || fail "axlewatch alarms"
n=$(printf '%s' "$alarms" | grep -o '"tss"' | wc -l)
[ "$n" -ge 1 ] || fail "no alarm in the journal: $alarms"
ok "$n alarms journalled"
summary=$(grep -o '^{"frames".*' "$daemon_log" | tail -n 1)
[ -n "$summary" ] || fail "no summary in the daemon's log"
played=$(wc -l < "$log")
case "$summary" in
  *"\"frames\":$played,"*'"lost_blocks":0,'*) ok "all $played frames received, none lost: $summary" ;;
  *) fail "$played frames played, the daemon's summary: $summary" ;;
esac

# A configuration it refuses (exit status 2) is not restarted over and over: the unit fails
# once and says why.
# Named to sort after test.conf, whose interface it overrides.
printf '[Service]\nEnvironment=AXLEWATCH__CAN__INTERFACES=nosuchcan0\n' \
  > /etc/systemd/system/axlewatch.service.d/zz-refused.conf
systemctl daemon-reload || fail "daemon-reload"
systemctl reset-failed axlewatch 2>/dev/null
systemctl start axlewatch
i=0
while [ "$(systemctl show -p ActiveState --value axlewatch)" != failed ] && [ $i -lt 40 ]; do
  sleep 0.5
  i=$((i + 1))
done
sleep 3 # RestartSec=2: a restart, were there one, would have come by now
state=$(systemctl show -p ActiveState --value axlewatch)
code=$(systemctl show -p ExecMainStatus --value axlewatch)
restarts=$(systemctl show -p NRestarts --value axlewatch)
[ "$state" = failed ] && [ "$code" = 2 ] && [ "$restarts" = 0 ] ||
  fail "refused configuration: state $state, exit status $code, $restarts restarts"
grep -q 'nosuchcan0' "$daemon_log" || fail "the refusal does not name the interface"
ok "a refused configuration stops the unit (exit status 2) without restarts"
exit 0
