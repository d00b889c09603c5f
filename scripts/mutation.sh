#!/usr/bin/env bash
# Mutation testing (mutmut 3) of the core: do the tests catch what they claim to?
#
#   scripts/mutation.sh                              # every file issue 11 names (hours on 2 cores)
#   scripts/mutation.sh src/f110nav/core/prediction.py   # one file
#   MUTATION_CHILDREN=1 scripts/mutation.sh ...      # leave a core free (default: all cores)
#   MUTATION_TESTS="tests/core/test_speed_loop.py" scripts/mutation.sh FILE
#                                                    # only these tests (a lower bound on the kill
#                                                    # rate, far quicker for functions every test runs)
#   MUTATION_SURVIVORS=DIR scripts/mutation.sh FILE  # also write each survivor's diff to DIR/<mutant>.diff
#   MUTATION_ONLY='*_search__mutmut_* *observe__mutmut_*' scripts/mutation.sh FILE
#                                                    # only the mutants whose names match one of these
#                                                    # patterns (fnmatch, space-separated; a class
#                                                    # method's name is Class + U+01C1 + method); the
#                                                    # table then counts those alone
#
# mutmut copies the package into mutants/ and imports it from there, so it runs in a venv of
# its own (.venv-mutation) where f110nav itself is not installed, on a copy of the committed
# tree (the working tree is never touched). Prints killed / survived / untested per file.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD
FILES=("$@")
if [ ${#FILES[@]} -eq 0 ]; then
  FILES=(src/f110nav/core/prediction.py src/f110nav/core/control_law.py src/f110nav/core/speed_loop.py
         src/f110nav/core/navigation.py src/f110nav/core/learning.py src/f110nav/core/estimator.py)
fi
VENV=$ROOT/.venv-mutation
if [ ! -x "$VENV/bin/mutmut" ]; then
  python3 -m venv "$VENV"
  "$VENV/bin/pip" install --quiet numpy typer rich pytest hypothesis matplotlib 'mutmut>=3,<4' 2>/dev/null
fi
TESTS=(${MUTATION_TESTS:-tests/core/ tests/sim/ tests/test_acceptance.py})
read -r -a ONLY <<< "${MUTATION_ONLY:-}"  # patterns, unexpanded
SELECTION=$(printf '"%s", ' "${TESTS[@]}")
SELECTION=${SELECTION%, }
WORK=$(mktemp -d /tmp/f110nav-mutation.XXXXXX)
trap 'rm -rf "$WORK"' EXIT
echo "tests: ${TESTS[*]}"
echo "| file | mutants | killed | survived | no test reaches it | timeout | killed of tested |"
echo "|---|---|---|---|---|---|---|"
for file in "${FILES[@]}"; do
  rm -rf "$WORK/tree" && mkdir -p "$WORK/tree"
  git archive HEAD | tar -x -C "$WORK/tree"  # the committed tree
  cat >> "$WORK/tree/pyproject.toml" <<TOML

[tool.mutmut]
source_paths = ["$file"]
pytest_add_cli_args_test_selection = [$SELECTION]
also_copy = ["src/", "tests/"]
TOML
  (cd "$WORK/tree" && F110NAV_EXAMPLES=25 "$VENV/bin/mutmut" run --max-children "${MUTATION_CHILDREN:-$(nproc)}" "${ONLY[@]}" >/dev/null 2>&1 || true)
  only() {  # the results lines of the mutants MUTATION_ONLY selects (all without it)
    python3 -c 'import fnmatch, sys
patterns = sys.argv[1].split() or ["*"]
for line in sys.stdin:
    if any(fnmatch.fnmatch(line.split(":")[0].strip(), p) for p in patterns):
        sys.stdout.write(line)' "${MUTATION_ONLY:-}"
  }
  counts=$(cd "$WORK/tree" && "$VENV/bin/mutmut" results --all true 2>/dev/null | only | awk -F': ' '{print $NF}' | sort | uniq -c)
  get() { echo "$counts" | awk -v k="$1" '$2 == k {print $1}' | head -1; }
  killed=$(get killed); survived=$(get survived); untested=$(get "no"); timeout=$(get timeout)
  killed=${killed:-0}; survived=${survived:-0}; untested=${untested:-0}; timeout=${timeout:-0}
  total=$((killed + survived + untested + timeout))
  tested=$((killed + survived + timeout))
  share=$(python3 -c "print(f'{100 * ($killed + $timeout) / max($tested, 1):.0f} %')")
  echo "| ${file#src/f110nav/} | $total | $killed | $survived | $untested | $timeout | $share |"
  if [ -n "${MUTATION_SURVIVORS:-}" ]; then
    mkdir -p "$MUTATION_SURVIVORS"
    (cd "$WORK/tree" && "$VENV/bin/mutmut" results 2>/dev/null | only | awk -F': ' '$NF == "survived" {print $1}' | sed 's/^ *//' |
      while read -r name; do "$VENV/bin/mutmut" show "$name" < /dev/null > "$MUTATION_SURVIVORS/$name.diff" 2>&1; done)
  fi
done
