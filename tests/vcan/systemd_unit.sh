#!/bin/sh
# The service as it is installed for real. Run as a unit of systemd, PID 1 of the test VM
# (AXLEWATCH_VM_SYSTEMD=1 tests/vcan/vm.sh sh tests/vcan/systemd_unit.sh LOG BIN_DIR DEB, as
# tests/systemd.rs does; BIN_DIR holds the built axlewatch-sim and the subscriber example, DEB
# is the package `cargo deb` made): installs the package with dpkg (its user, files and unit),
# starts the unit with systemctl on interfaces that do not exist yet (the only change, a
# drop-in: the interfaces vcan2 and vcan3, the log to a file and more time to stop: under QEMU's
# emulation the pipeline runs several times slower than real time, so draining what is queued
# at SIGTERM takes minutes, not the unit's 30 s), creates them late and checks that
# the daemon opens them without a restart, checks the process runs as the unprivileged user
# with no capabilities, no new privileges, a read-only system and a private /tmp, plays the
# rendered run LOG on them while a subscriber running as the service's unprivileged
# user (not root) receives its alarms over iceoryx2, stops the unit and reads the alarms from
# its journal.
set -u
log=$1
bin_dir=$2
deb=$3
iface=vcan2 # and vcan3, the second bus
daemon_log=/run/axw-daemon.log
fail() {
  echo "systemd-unit: FAIL: $*"
  echo "--- systemctl status axlewatch"; systemctl --no-pager status axlewatch 2>&1 | tail -n 20
  echo "--- the daemon's log"; tail -n 30 "$daemon_log" 2>/dev/null
  exit 1
}
ok() { echo "systemd-unit: ok: $*"; }
# Waits up to $1 half-seconds for the daemon's log to hold $2.
wait_log() {
  j=0
  until grep -q "$2" "$daemon_log" 2>/dev/null; do
    j=$((j + 1))
    [ $j -le "$1" ] || return 1
    sleep 0.5
  done
}

dpkg -i "$deb" > /run/axw-dpkg.log 2>&1 || { cat /run/axw-dpkg.log; fail "dpkg -i $deb"; }
getent passwd axlewatch > /dev/null || fail "the package made no user axlewatch"
for f in /usr/bin/axlewatch /usr/share/axlewatch/axlewatch-compact.onnx /usr/share/axlewatch/axlewatch.dbc \
  /etc/axlewatch/axlewatch.toml /usr/lib/systemd/system/axlewatch.service; do
  [ -f "$f" ] || fail "the package installed no $f"
done
[ "$(systemctl is-enabled axlewatch 2>&1)" = disabled ] || fail "the unit is $(systemctl is-enabled axlewatch 2>&1) after install, not disabled"
ok "installed with dpkg: user axlewatch, binary, model, DBC, configuration, unit (disabled until configured)"
runuser -u axlewatch -- /usr/bin/axlewatch check > /run/axw-check.log 2>&1 \
  || { cat /run/axw-check.log; fail "axlewatch check of the installed configuration"; }
grep -q "configuration is valid" /run/axw-check.log || fail "check: $(cat /run/axw-check.log)"
ok "the installed configuration checks as the service's user, as installed (no overrides)"
mkdir -p /etc/systemd/system/axlewatch.service.d
cat > /etc/systemd/system/axlewatch.service.d/test.conf <<EOF
[Service]
Environment=AXLEWATCH__CAN__INTERFACES=vcan2,vcan3
# An uplink to a broker nobody runs here: refused (or unreachable), never forbidden.
Environment=AXLEWATCH__UPLINK__URL=mqtt://127.0.0.1:9 AXLEWATCH__UPLINK__TRAIN=T1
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

wait_log 60 "uplink: .*os error" || fail "no word from the uplink"
uplink=$(grep -m1 -o 'uplink: [^;]*' "$daemon_log")
case "$uplink" in
  *"Address family not supported"*) fail "the unit forbids the uplink's TCP: $uplink" ;;
esac
ok "the uplink may reach its broker over TCP ($uplink)"

# The CAN adapter comes late (a USB adapter enumerated after the unit started).
grep -q "\"$iface\" does not exist yet; waiting for it" "$daemon_log" || fail "no word of the missing $iface"
sleep 5
[ "$(systemctl show -p ActiveState --value axlewatch)" = active ] && [ "$(systemctl show -p NRestarts --value axlewatch)" = 0 ] \
  || fail "waiting for $iface: the unit is $(systemctl show -p ActiveState --value axlewatch) after $(systemctl show -p NRestarts --value axlewatch) restarts"
for i in vcan2 vcan3; do
  ip link add dev $i type vcan && ip link set $i mtu 72 && ip link set $i up || fail "cannot create $i"
done
wait_log 120 "can_source{iface=vcan3}.*CAN interface open" && wait_log 20 "can_source{iface=vcan2}.*CAN interface open" \
  || fail "vcan2 and vcan3 not opened within 60 s of appearing"
[ "$(systemctl show -p NRestarts --value axlewatch)" = 0 ] || fail "restarted while waiting for the interfaces"
ok "waited for the late interfaces vcan2 and vcan3 and opened them when they appeared, without a restart"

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

# A subscriber as the service's user, not root, with the unit's iceoryx2 root path.
sub_out=/run/axw-sub.jsonl
runuser -u axlewatch -- "$bin_dir/examples/subscriber" axlewatch/alarms 1024 0 /run/axlewatch/iceoryx2/ \
  > "$sub_out" 2> /run/axw-sub.err &
sub_pid=$!
j=0
until grep -q "subscribed to" /run/axw-sub.err 2>/dev/null; do
  j=$((j + 1))
  { [ $j -le 240 ] && kill -0 "$sub_pid" 2>/dev/null; } || { cat /run/axw-sub.err; fail "the subscriber did not subscribe"; }
  sleep 0.5
done
sub_uid=$(pgrep -u axlewatch -f examples/subscriber | head -n 1 | xargs -r -I{} awk '/^Uid:/ {print $2}' /proc/{}/status)
[ "$sub_uid" = "$uid" ] || fail "the subscriber runs as uid '$sub_uid', not axlewatch's $uid"
ok "a subscriber runs as axlewatch (uid $sub_uid) with the unit's root path"

"$bin_dir/axlewatch-sim" play "$log" --iface "$iface" || fail "play"
ok "played $log on $iface"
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
# Beside the log, for tests/systemd.rs to check against the record's schema.
printf '%s\n' "$alarms" > "$(dirname "$log")/journalled.json"
ok "$n alarms journalled"
pkill -TERM -u axlewatch -f examples/subscriber; wait "$sub_pid" 2>/dev/null
# Revisions come again with the alarm's id: count ids.
got=$(grep -o '"id":"[^"]*"' "$sub_out" | sort -u | wc -l)
[ "$got" = "$n" ] || { cat /run/axw-sub.err; fail "the unprivileged subscriber received $got alarms of the $n journalled"; }
ok "the unprivileged subscriber received all $n alarms"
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
printf '[Service]\nEnvironment=AXLEWATCH__CAN__INTERFACES=no/such/can0\n' \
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
grep -q 'no/such/can0' "$daemon_log" || fail "the refusal does not name the interface"
ok "a refused configuration stops the unit (exit status 2) without restarts"

# The back office's unit, installed beside it, runs hardened as axlewatch: its database in
# /var/lib/axlewatch, its broker tried over TCP (none runs here), its HTTP pages served.
office_log=/run/axw-office.log
mkdir -p /etc/systemd/system/axlewatch-office.service.d
printf '[Service]\nEnvironment=AXLEWATCH__OFFICE__BROKER=mqtt://127.0.0.1:9\nStandardOutput=append:%s\nStandardError=append:%s\n' \
  "$office_log" "$office_log" > /etc/systemd/system/axlewatch-office.service.d/test.conf
[ "$(systemctl is-enabled axlewatch-office 2>&1)" = disabled ] || fail "the office's unit is $(systemctl is-enabled axlewatch-office 2>&1), not disabled"
systemctl daemon-reload || fail "daemon-reload"
systemctl start axlewatch-office || fail "systemctl start axlewatch-office"
i=0
until grep -q "broker not reachable" "$office_log" 2>/dev/null; do
  i=$((i + 1))
  [ $i -le 60 ] || { cat "$office_log"; fail "the office did not try its broker within 30 s"; }
  sleep 0.5
done
sleep 2
[ "$(systemctl show -p ActiveState --value axlewatch-office)" = active ] && [ "$(systemctl show -p NRestarts --value axlewatch-office)" = 0 ] \
  || { cat "$office_log"; fail "the office's unit is $(systemctl show -p ActiveState --value axlewatch-office)"; }
[ "$(stat -c %U /var/lib/axlewatch/office.db)" = axlewatch ] || fail "no office database of axlewatch's in /var/lib/axlewatch"
grep -q "refused\|os error" "$office_log" && ! grep -q "Address family not supported" "$office_log" \
  || { cat "$office_log"; fail "the office's broker: not tried over TCP"; }
systemctl stop axlewatch-office || fail "systemctl stop axlewatch-office"
ok "the back office's unit runs as axlewatch, its database in /var/lib/axlewatch, its broker tried over TCP"
exit 0
