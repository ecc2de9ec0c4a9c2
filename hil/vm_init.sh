#!/bin/busybox sh
# /init of the activebelt QEMU guest (built into the initramfs by hil/vm.py; runs as PID 1).
# It mounts the host root read-only, brings up vcan0, runs the job from the "job" 9p share inside
# a chroot of the host and powers off. The host reads rc/stdout/stderr back from the job share.
/bin/busybox --install -s /bin
export PATH=/bin

# Any set-up failure ends the guest at once; the host then reports the console tail.
fail() { echo "activebelt-vm: FAIL: $*"; sync; poweroff -f; }

mkdir -p /proc /sys /dev /host
mount -t proc proc /proc
mount -t sysfs sysfs /sys
mount -t devtmpfs devtmpfs /dev

# modules.order lists the .ko files with dependencies first (worked out on the host).
for m in $(cat /modules.order); do
    insmod "/modules/$m" || fail "insmod $m"
done

NINEP=trans=virtio,version=9p2000.L
# cache=loose on the read-only root halves python start-up (imports are many small 9p reads);
# the writable shares stay uncached so the host sees every write.
mount -t 9p -o "$NINEP,ro,cache=loose,msize=512000" hostroot /host || fail "mount of the host root (9p)"
mount -t proc proc /host/proc || fail "proc in /host"
mount -t sysfs sysfs /host/sys || fail "sysfs in /host"
mount -t devtmpfs devtmpfs /host/dev || fail "devtmpfs in /host"
mkdir -p /host/dev/shm /host/dev/pts
mount -t tmpfs -o mode=1777 shm /host/dev/shm
mount -t devpts devpts /host/dev/pts
# Writable scratch on the chroot's /run: the host's runtime state means nothing in the guest, and
# no checkout or venv lives there (a tmpfs over them would hide them).
mount -t tmpfs -o mode=755 run /host/run || fail "tmpfs on /host/run"
J=/host/run/activebelt/job
mkdir -p $J /host/run/activebelt/tmp /host/run/activebelt/home
chmod 1777 /host/run/activebelt/tmp
# Programs the run carries in the initramfs (hil.vm.run_in_vm's programs: the C firmware) go where
# the chroot sees them; the host root holds no build of them for the guest.
if [ -d /firmware ]; then
    mkdir -p /host/run/activebelt/bin
    cp /firmware/* /host/run/activebelt/bin/ || fail "copy of the run's programs"
    chmod 755 /host/run/activebelt/bin/*
fi
mount -t 9p -o "$NINEP" job $J || fail "mount of the job share (9p)"
. $J/config
# The output folder keeps its host path inside the chroot (mkdir only matters below /run).
mkdir -p "/host$OUT_DIR" 2>/dev/null
mount -t 9p -o "$NINEP" outdir "/host$OUT_DIR" || fail "mount of the output share at $OUT_DIR"

ip link set lo up
ip link add dev vcan0 type vcan || fail "ip link add vcan0"
ip link set vcan0 mtu 72 || fail "vcan0 mtu 72 (CAN FD)"
ip link set up vcan0 || fail "vcan0 up"

uname -r > $J/kernel
echo "activebelt-vm: running job"
chroot /host /bin/sh /run/activebelt/job/run.sh </dev/null >$J/stdout 2>$J/stderr
echo $? > $J/rc
echo "activebelt-vm: job done rc=$(cat $J/rc)"
sync
poweroff -f
