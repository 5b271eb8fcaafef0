#!/bin/sh
# C-level regression tests of the VM core.
#   sh csrc/tools/tests/run.sh [BVMRUN]
# Compiles every scripts/*.bzz with the Python compiler (src/pybuzz), runs it
# with bvmrun and compares stdout+stderr (error positions normalised to POS)
# with scripts/*.out; then builds and runs test_core.c (C API tests).
set -u
HERE=$(cd "$(dirname "$0")" && pwd)
ROOT=$(cd "$HERE/../../.." && pwd)
BVMRUN=${1:-$ROOT/csrc/tools/bvmrun}
BVMDIR=$ROOT/csrc/bvm
TMP=$(mktemp -d)
trap 'rm -rf "$TMP"' EXIT
fail=0; n=0
for src in "$HERE"/scripts/*.bzz; do
  name=$(basename "$src" .bzz)
  # Identifiers of run-time strings (and so table order) depend on whether a dead
  # string was collected before its text is made again: scripts that pin them
  # are meaningful only with the normal collection schedule, not under GC stress.
  if [ "${GC_STRESS:-0}" = 1 ] && grep -q '^# gc-schedule-dependent' "$src"; then
    echo "(not under GC stress: $name)"; continue
  fi
  n=$((n+1))
  if ! python3 -c "import sys; sys.path.insert(0, '$ROOT/src')
from pybuzz.compiler import compile_file
open('$TMP/$name.bo', 'wb').write(compile_file('$src'))" 2>"$TMP/$name.cerr"; then
    echo "FAIL $name (compile): $(cat "$TMP/$name.cerr" | tail -1)"; fail=$((fail+1)); continue
  fi
  (cd "$TMP" && "$BVMRUN" -q -b 100000000 "$name.bo") >"$TMP/$name.got" 2>&1
  sed -i 's/abnormally at .* : /abnormally at POS : /' "$TMP/$name.got"
  if cmp -s "$TMP/$name.got" "$HERE/scripts/$name.out"; then :; else
    echo "FAIL $name"; diff "$HERE/scripts/$name.out" "$TMP/$name.got" | head -10; fail=$((fail+1))
  fi
done
echo "scripts: $((n-fail))/$n passed"
if python3 "$HERE/test_verify.py" "$BVMRUN"; then :; else fail=$((fail+1)); fi
CC=${CC:-cc}
if $CC -std=c11 -O1 -g -Wall -Wextra -Wpedantic -Werror ${TEST_CFLAGS:-} -I"$BVMDIR" "$HERE/test_core.c" \
    -Wl,--whole-archive "$BVMDIR/${BVMLIB:-build/libbvm.a}" -Wl,--no-whole-archive -lm \
    -o "$TMP/test_core"; then
  "$TMP/test_core" "$TMP" || fail=$((fail+1))
else
  echo "FAIL test_core (build)"; fail=$((fail+1))
fi
[ $fail -eq 0 ] && echo "ALL PASSED" || echo "$fail FAILED"
[ $fail -eq 0 ]
