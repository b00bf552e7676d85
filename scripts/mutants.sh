#!/usr/bin/env bash
# Mutation testing of the algorithm files with cargo-mutants (https://mutants.rs): on
# demand, not in CI (every listed file: over two hours on 2 cores). Which files, what is
# excluded and how each mutant is tested are in .cargo/mutants.toml.
#
#   scripts/mutants.sh                      # every algorithm file
#   scripts/mutants.sh --config F           # F: a copy of .cargo/mutants.toml listing fewer
#                                           # files (--file adds to examine_globs, it does
#                                           # not narrow them); extra arguments go to
#                                           # cargo mutants
#   scripts/mutants.sh --iterate            # only what the last run did not catch
#
# Prints, per file, the mutants tried, caught, missed, timed out and unviable, and the
# score (caught + timed out over the viable ones); the survivors are listed in
# target/mutants/mutants.out/missed.txt. Exits 0 even when mutants survive (read the table).
set -euo pipefail
cd "$(dirname "$0")/.."

if ! cargo mutants --version 2>/dev/null | grep -Eq '^cargo-mutants (2[7-9]|[3-9][0-9])\.'; then
    cargo install cargo-mutants --locked --version '>=27.0.0'
fi

out="${MUTANTS_OUT:-target/mutants}"
mkdir -p "$out"
start=$(date +%s)
status=0
cargo mutants --workspace --jobs "${MUTANTS_JOBS:-2}" --output "$out" "$@" || status=$?
# 0: every mutant caught; 2: some missed; 3: some timed out. Anything else is a failure of
# the run itself (e.g. the unmutated tree does not pass its tests).
if [ "$status" -ne 0 ] && [ "$status" -ne 2 ] && [ "$status" -ne 3 ]; then
    echo "cargo mutants failed with exit code $status" >&2
    exit "$status"
fi
elapsed=$(( $(date +%s) - start ))

dir="$out/mutants.out"
# Each outcome file lists one mutant per line as `path:line:col: description`.
awk -v elapsed="$elapsed" '
    FNR == 1 {
        kind = FILENAME; sub(/.*\//, "", kind); sub(/\.txt$/, "", kind)
        # An --iterate run keeps what earlier runs caught in previously_caught.txt.
        if (kind == "previously_caught") kind = "caught"
    }
    {
        file = $0; sub(/:.*/, "", file)
        n[file, kind]++; files[file] = 1; total[kind]++
    }
    END {
        printf "| file | tried | caught | missed | timeout | unviable | score |\n"
        printf "|---|---|---|---|---|---|---|\n"
        m = 0
        for (f in files) names[++m] = f
        for (i = 2; i <= m; i++) {
            v = names[i]
            for (j = i - 1; j >= 1 && names[j] > v; j--) names[j + 1] = names[j]
            names[j + 1] = v
        }
        for (i = 1; i <= m; i++) {
            f = names[i]
            c = n[f, "caught"] + 0; s = n[f, "missed"] + 0
            t = n[f, "timeout"] + 0; u = n[f, "unviable"] + 0
            viable = c + s + t
            printf "| `%s` | %d | %d | %d | %d | %d | %s |\n", f, viable + u, c, s, t, u, \
                viable ? sprintf("%.1f %%", 100 * (c + t) / viable) : "–"
        }
        c = total["caught"] + 0; s = total["missed"] + 0
        t = total["timeout"] + 0; u = total["unviable"] + 0
        printf "| all | %d | %d | %d | %d | %d | %.1f %% |\n", c + s + t + u, c, s, t, u, \
            100 * (c + t) / (c + s + t)
        printf "\nwall time %d min %d s\n", elapsed / 60, elapsed % 60
    }
' "$dir/caught.txt" "$dir/missed.txt" "$dir/timeout.txt" "$dir/unviable.txt" \
    $( [ -f "$dir/previously_caught.txt" ] && echo "$dir/previously_caught.txt" )
