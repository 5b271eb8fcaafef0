#!/bin/sh
# Differential fuzzing of the superinstructions: runs the same mutated
# modules on the normal VM and on a -DBVM_NO_SUPERINSTR build and compares
# results, error offsets, instruction counts and log output.
#   sh csrc/tools/tests/fuzz_diff.sh ITERS SEED FILE.bo...
# (each build runs in its own copy of the files, because io scripts write
# files in the working directory)
set -eu
HERE=$(cd "$(dirname "$0")" && pwd)
BVM=$(cd "$HERE/../../bvm" && pwd)
ITERS=$1; SEED=$2; shift 2
TMP=$(mktemp -d)
trap 'rm -rf "$TMP"' EXIT
make -s -C "$BVM" >/dev/null
make -s -C "$BVM" CFLAGS=-DBVM_NO_SUPERINSTR BUILD=build-nosi SUFFIX=-nosi build-nosi/libbvm.a >/dev/null
for v in build build-nosi; do
  cc -std=c11 -O2 -I"$BVM" "$HERE/../fuzz_module.c" -Wl,--whole-archive \
    "$BVM/$v/libbvm.a" -Wl,--no-whole-archive -lm -o "$TMP/fz-$v"
  mkdir "$TMP/$v"
  for f in "$@"; do cp "$f" "$TMP/$v/"; done
  (cd "$TMP/$v" && FUZZ_TRACE=1 "$TMP/fz-$v" -m "$ITERS" "$SEED" *.bo >"$TMP/$v.trace")
done
if cmp -s "$TMP/build.trace" "$TMP/build-nosi.trace"; then
  echo "fuzz_diff: $(wc -l <"$TMP/build.trace") runs identical"
else
  diff "$TMP/build.trace" "$TMP/build-nosi.trace" | head -20
  exit 1
fi
