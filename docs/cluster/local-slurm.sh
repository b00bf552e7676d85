#!/bin/bash
# Starts a one-node Slurm cluster on this machine (Debian's slurm-wlm and munge, as root)
# and runs docs/cluster/sweep.sbatch on it end to end, then checks that the merged table
# equals the unsharded sweep's. Not part of CI:
#
#   apt-get install -y slurm-wlm munge && bash docs/cluster/local-slurm.sh
set -euo pipefail
repo=$(cd "$(dirname "$0")/../.." && pwd)
work=$(mktemp -d /tmp/direx-slurm.XXXXXX)
host=$(hostname -s)
cpus=$(nproc)

cargo build --release --manifest-path "$repo/Cargo.toml" --bin direx
export PATH="$repo/target/release:$PATH"

# munge: a key and the daemon.
mkdir -p /etc/munge /var/log/munge /run/munge /var/lib/munge
[ -s /etc/munge/munge.key ] || dd if=/dev/urandom bs=1 count=1024 of=/etc/munge/munge.key status=none
chown -R munge:munge /etc/munge /var/log/munge /run/munge /var/lib/munge 2>/dev/null || true
chmod 400 /etc/munge/munge.key
pgrep -x munged >/dev/null || runuser -u munge -- /usr/sbin/munged

# Slurm: one node with every core, one partition, state under $work.
mkdir -p "$work/state" "$work/spool" /etc/slurm
cat > /etc/slurm/slurm.conf <<CONF
ClusterName=direx-local
SlurmctldHost=$host
AuthType=auth/munge
SlurmUser=root
StateSaveLocation=$work/state
SlurmdSpoolDir=$work/spool
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
ReturnToService=2
SlurmctldLogFile=$work/slurmctld.log
SlurmdLogFile=$work/slurmd.log
NodeName=$host CPUs=$cpus State=UNKNOWN
PartitionName=debug Nodes=ALL Default=YES MaxTime=INFINITE State=UP
CONF
slurmctld
slurmd
trap 'scancel --user=root 2>/dev/null || true; pkill -x slurmd || true; pkill -x slurmctld || true' EXIT
for _ in $(seq 30); do sinfo -h -o %T 2>/dev/null | grep -q idle && break; sleep 1; done
sinfo

cd "$work"
# One CPU per task so that the two cores run two shards at a time.
sed 's/^#SBATCH --cpus-per-task=2/#SBATCH --cpus-per-task=1/' "$repo/docs/cluster/sweep.sbatch" > sweep.sbatch
SHARDS=4 bash sweep.sbatch
for _ in $(seq 300); do
  [ -z "$(squeue -h)" ] && break
  sleep 1
done
sacct -n -X -o JobID,JobName,State 2>/dev/null || squeue
cat direx-merge-*.log
direx sweep viapoint --learner pi2 --grid sigma=5,10,20,40 --grid n_best=3,5,10 \
  --series 15 --iterations 100 --at 10,100 --out "$work/unsharded" > /dev/null
if cmp "$work/out/sweep/sweep.csv" "$work/unsharded/sweep.csv"; then
  echo "merged sweep.csv equals the unsharded sweep's ($work)"
else
  echo "merged sweep.csv differs from the unsharded sweep's ($work)"
  exit 1
fi
