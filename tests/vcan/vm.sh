#!/usr/bin/env bash
# Runs a command where SocketCAN vcan interfaces exist.
#
#   tests/vcan/vm.sh CMD [ARGS...]
#
# If this host can load vcan (a normal Linux box), the command runs here after vcan0/vcan1
# are created. Otherwise (this project's CI kernel has no CAN at all) it boots a small QEMU
# virtual machine with a stock Debian kernel that has vcan, shares this machine's root
# read-only (overlay + tmpfs on top) and the repository read-write at the same path, creates
# vcan0/vcan1 inside, runs the command there and returns its exit code.
#
# Assets (kernel, modules, initramfs) are cached under target/vcan-vm. Needs apt (Debian):
# qemu-system-x86, busybox-static, can-utils. Set AXLEWATCH_VCAN_TIMEOUT_S (default 900).
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
repo=$(cd "$here/../.." && pwd)
cache="$repo/target/vcan-vm"
timeout_s=${AXLEWATCH_VCAN_TIMEOUT_S:-900}
[ $# -ge 1 ] || { echo "usage: $0 CMD [ARGS...]" >&2; exit 2; }

setup_vcan() {
  for i in vcan0 vcan1; do
    ip link show "$i" >/dev/null 2>&1 || ip link add dev "$i" type vcan
    ip link set "$i" mtu 72
    ip link set "$i" up
  done
}

# AXLEWATCH_VM_SYSTEMD=1: boot systemd in the VM and run the command as a unit of it (to
# test the service unit for real; never on this host, whose system it would change).
systemd=${AXLEWATCH_VM_SYSTEMD:-0}
[ "$systemd" = 1 ] && AXLEWATCH_FORCE_VM=1

# 1. A host that has vcan: use it directly.
if [ "${AXLEWATCH_FORCE_VM:-0}" != 1 ] && { ip link show vcan0 >/dev/null 2>&1 || modprobe vcan 2>/dev/null; }; then
  setup_vcan
  export AXLEWATCH_VCAN_INSIDE=1
  exec "$@"
fi

apt_install() {
  local missing=()
  command -v qemu-system-x86_64 >/dev/null || missing+=(qemu-system-x86)
  [ -x /bin/busybox ] || [ -x /usr/bin/busybox ] || missing+=(busybox-static)
  command -v candump >/dev/null || missing+=(can-utils)
  command -v xz >/dev/null || missing+=(xz-utils)
  command -v cpio >/dev/null || missing+=(cpio)
  if [ ${#missing[@]} -gt 0 ]; then
    echo "vcan-vm: installing ${missing[*]}" >&2
    if [ "$(id -u)" != 0 ]; then echo "vcan-vm: need root (or sudo) to apt-get install ${missing[*]}" >&2; exit 2; fi
    apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
  fi
}

build_assets() {
  mkdir -p "$cache"
  [ -f "$cache/ready" ] && return 0
  apt_install
  local work="$cache/build"; rm -rf "$work"; mkdir -p "$work"
  # The kernel package linux-image-amd64 depends on now (old ABIs leave the mirror).
  [ -n "$(find /var/lib/apt/lists -name '*Packages*' 2>/dev/null | head -n1)" ] || apt-get update -qq
  local pkg
  pkg=$(apt-cache depends linux-image-amd64 | awk '/Depends: linux-image-[0-9]/{print $2; exit}')
  [ -n "$pkg" ] || { echo "vcan-vm: cannot resolve the kernel package of linux-image-amd64" >&2; exit 2; }
  echo "vcan-vm: fetching $pkg" >&2
  (cd "$work" && apt-get download "$pkg" >/dev/null 2>&1) || { apt-get update -qq; (cd "$work" && apt-get download "$pkg" >/dev/null); }
  dpkg -x "$work"/linux-image-*.deb "$work/pkg"
  local kver; kver=$(ls "$work/pkg/lib/modules")
  local bz; bz=$(ls "$work"/pkg/boot/vmlinuz-*)
  # Cut the uncompressed vmlinux out of the bzImage (xz payload) to boot through PVH:
  # skips the decompressor, which is slow under emulation.
  local off; off=$(grep -abo $'\xfd7zXZ\x00' "$bz" | head -n1 | cut -d: -f1)
  tail -c +"$((off + 1))" "$bz" | xz -dc --single-stream > "$cache/vmlinux" 2>/dev/null || true
  [ -s "$cache/vmlinux" ] || { echo "vcan-vm: could not extract vmlinux from $bz" >&2; exit 2; }
  # initramfs: busybox, the modules (uncompressed), and init.
  local ir="$work/initramfs"; mkdir -p "$ir"/{bin,mod,proc,sys,dev,mnt,newroot,lower,upper,work}
  cp "$(command -v busybox)" "$ir/bin/busybox"
  local m
  for m in virtio_ring virtio virtio_pci_modern_dev virtio_pci_legacy_dev virtio_pci 9pnet 9pnet_virtio netfs fscache 9p overlay can can-raw can-dev vcan; do
    local f; f=$(find "$work/pkg/lib/modules/$kver" -name "${m}.ko*" -o -name "${m//-/_}.ko*" | head -n1)
    if [ -z "$f" ]; then echo "vcan-vm: module $m not in $pkg (built in?)" >&2; continue; fi
    case "$f" in
      *.xz) xz -dc "$f" > "$ir/mod/$m.ko" ;;
      *.zst) zstd -dqc "$f" > "$ir/mod/$m.ko" ;;
      *) cp "$f" "$ir/mod/$m.ko" ;;
    esac
  done
  cp "$here/vm-init" "$ir/init"; chmod +x "$ir/init"
  (cd "$ir" && find . | cpio -o -H newc --quiet) > "$cache/initramfs.cpio"
  rm -rf "$work"
  touch "$cache/ready"
}

build_assets
# Inputs change rarely; rebuild the initramfs when init changes.
if [ "$here/vm-init" -nt "$cache/initramfs.cpio" ]; then rm -f "$cache/ready"; build_assets; fi
run="$cache/run.$$"; mkdir -p "$run"
trap 'rm -rf "$run"' EXIT
# The command and its environment travel in a script on the shared work directory.
{
  echo "#!/bin/sh"
  echo "cd $(printf '%q' "$PWD")"
  for v in PATH HOME CARGO_HOME RUSTUP_HOME AXLEWATCH_VCAN_INSIDE RUST_BACKTRACE RUST_LOG; do
    [ -n "${!v:-}" ] && printf 'export %s=%q\n' "$v" "${!v}"
  done
  echo "export AXLEWATCH_VCAN_INSIDE=1"
  printf '%q ' "$@"; echo
} > "$run/cmd.sh"
chmod +x "$run/cmd.sh"
echo "vcan-vm: booting (QEMU TCG) to run: $*" >&2
set +e
timeout -k 10 "$timeout_s" qemu-system-x86_64 \
  -machine pc -accel tcg,thread=multi -cpu max -smp 1 -m 1024 \
  -nographic -no-reboot -nic none -serial mon:stdio -display none -monitor none \
  -kernel "$cache/vmlinux" -initrd "$cache/initramfs.cpio" \
  -append "console=ttyS0 quiet panic=-1 axw_repo=$repo axw_run=$run axw_systemd=$systemd" \
  -fsdev local,id=root,path=/,security_model=none,readonly=on,multidevs=remap -device virtio-9p-pci,fsdev=root,mount_tag=hostroot \
  -fsdev local,id=repo,path="$repo",security_model=none,multidevs=remap -device virtio-9p-pci,fsdev=repo,mount_tag=repo \
  < /dev/null | tr -d '\r'
qrc=${PIPESTATUS[0]}
set -e
if [ ! -f "$run/rc" ]; then
  echo "vcan-vm: the VM ended (qemu exit $qrc) without running the command to completion" >&2
  exit 3
fi
exit "$(cat "$run/rc")"
