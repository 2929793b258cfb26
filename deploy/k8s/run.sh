#!/usr/bin/env bash
# Runs the pipeline on Kubernetes (docs/scale.md): applies the manifests of this folder in order,
# each stage's Job waited for (`kubectl wait --for=condition=complete`) before the next starts,
# as Kubernetes has no dependencies between Jobs. The capture must be in the volume's capture/.
#
#   deploy/k8s/run.sh [SHARDS]      # the Indexed Jobs' task count (default: the manifests' 4)
#
# Environment: KUBECTL [kubectl], NAMESPACE [the context's], TIMEOUT per stage [24h].
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
shards=${1:-}
kubectl=${KUBECTL:-kubectl}
ns=()
[ -n "${NAMESPACE:-}" ] && ns=(--namespace "$NAMESPACE")
for f in "$here"/[0-9][0-9]-*.yaml; do
    manifest=$(cat "$f")
    if [ -n "$shards" ]; then
        # The Indexed Jobs' completions, parallelism and TWOLAYER_SHARDS (all 4 in the files).
        manifest=$(sed -E -e "s/^(  (completions|parallelism)): 4$/\1: $shards/" \
            -e "s/^( *value): \"4\"$/\1: \"$shards\"/" <<<"$manifest")
    fi
    "$kubectl" "${ns[@]}" apply -f - <<<"$manifest"
    name=$(sed -n 's/^  name: \(twolayer-.*\)$/\1/p' <<<"$manifest" | head -1)
    if grep -q '^kind: Job$' <<<"$manifest"; then
        echo "waiting for job/$name"
        "$kubectl" "${ns[@]}" wait --for=condition=complete --timeout="${TIMEOUT:-24h}" "job/$name"
    fi
done
