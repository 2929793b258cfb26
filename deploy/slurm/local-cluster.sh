#!/usr/bin/env bash
# A one-node Slurm cluster on this machine, for trying the array recipes and for the project's
# Slurm test (tests/slurm.rs): munged, slurmctld and slurmd as root with a generated slurm.conf
# under DIR (default /tmp/twolayer-slurm). Needs Debian's slurm-wlm and munge.
#
#   deploy/slurm/local-cluster.sh start [DIR]   # prints `export SLURM_CONF=DIR/slurm.conf`
#   deploy/slurm/local-cluster.sh stop [DIR]
set -euo pipefail
cmd=${1:?usage: local-cluster.sh start|stop [DIR]}
dir=${2:-/tmp/twolayer-slurm}
conf="$dir/slurm.conf"
case "$cmd" in
stop)
    for p in slurmd slurmctld; do
        if [ -f "$dir/$p.pid" ]; then
            pid=$(cat "$dir/$p.pid")
            kill "$pid" 2>/dev/null || true
            # Gone before this returns, so that a start right after talks to its own daemons.
            for _ in $(seq 1 50); do kill -0 "$pid" 2>/dev/null || break; sleep 0.2; done
        fi
    done
    exit 0
    ;;
start) ;;
*) echo "local-cluster.sh: unknown command $cmd (start or stop)" >&2; exit 2 ;;
esac
for b in munged slurmctld slurmd sbatch; do
    command -v "$b" >/dev/null || { echo "local-cluster.sh: $b not found (apt-get install slurm-wlm munge)" >&2; exit 1; }
done
export SLURM_CONF="$conf"
# Already up (an earlier start): reuse it.
if [ -f "$conf" ] && sinfo -h -o '%T' 2>/dev/null | grep -qE '^(idle|mixed|allocated)'; then
    echo "export SLURM_CONF=$conf"
    exit 0
fi
mkdir -p "$dir/state" "$dir/spool" "$dir/log"
host=$(hostname -s)
# The node as slurmd sees it (CPUs, memory), less a margin for the daemons.
node=$(slurmd -C | head -1)
cpus=$(sed -n 's/.*CPUs=\([0-9]*\).*/\1/p' <<<"$node")
mem=$(sed -n 's/.*RealMemory=\([0-9]*\).*/\1/p' <<<"$node")
cat >"$conf" <<CONF
ClusterName=twolayer
SlurmctldHost=$host
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
StateSaveLocation=$dir/state
SlurmdSpoolDir=$dir/spool
SlurmctldPidFile=$dir/slurmctld.pid
SlurmdPidFile=$dir/slurmd.pid
SlurmctldLogFile=$dir/log/slurmctld.log
SlurmdLogFile=$dir/log/slurmd.log
SlurmctldPort=6817
SlurmdPort=6818
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SwitchType=switch/none
MpiDefault=none
ReturnToService=2
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/filetxt
JobCompLoc=$dir/log/jobcomp.txt
MinJobAge=3600
NodeName=$host CPUs=$cpus RealMemory=$((mem - 512)) State=UNKNOWN
PartitionName=main Nodes=$host Default=YES MaxTime=INFINITE State=UP OverSubscribe=NO
CONF
# munge: the key Debian's package generated, or a new one.
if [ ! -s /etc/munge/munge.key ]; then
    mkdir -p /etc/munge && dd if=/dev/urandom of=/etc/munge/munge.key bs=1024 count=1 status=none
fi
chmod 400 /etc/munge/munge.key
mkdir -p /run/munge /var/log/munge /var/lib/munge
if ! munge -n >/dev/null 2>&1; then
    munged --force
fi
slurmctld -f "$conf"
slurmd -f "$conf"
# Wait for the node to take jobs.
for _ in $(seq 1 60); do
    if sinfo -h -o '%T' 2>/dev/null | grep -qE '^(idle|mixed|allocated)'; then
        echo "export SLURM_CONF=$conf"
        exit 0
    fi
    sleep 1
done
echo "local-cluster.sh: the node did not come up; see $dir/log/" >&2
sinfo >&2 || true
exit 1
