#!/bin/sh
# libFuzzer + AddressSanitizer + UBSan over the compiled core's plain C (analyzer/_core.c):
#
#     tests/fuzz/core_asan.sh [SECONDS]      (default 300; needs clang: apt-get install clang)
#
# Builds tests/fuzz/core_fuzz.c with -fsanitize=fuzzer,address,undefined, gives it the
# splitter's real length table, fuzzes starting from tests/fuzz/corpus/core/ (shared with the
# atheris target `python -m tests.fuzz.run core`, which compares the compiled scans with their
# Python twins), then merges into that corpus what adds coverage. A crash is saved there as
# crash-<sha1>, which tests/test_core.py then replays: keep it only once it is fixed.
set -eu
cd "$(dirname "$0")/../.."
seconds=${1:-300}
work=$(mktemp -d "${TMPDIR:-/tmp}/servoshark-core-fuzz.XXXXXX")
trap 'rm -rf "$work"' EXIT
mkdir "$work/found"
corpus=tests/fuzz/corpus/core
mkdir -p "$corpus"
clang -g -O1 -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=all -Wall -Wextra \
    -o "$work/core_fuzz" tests/fuzz/core_fuzz.c
python -c "
import sys
from tests.fuzz.targets import TOKENS, taken_table
open(sys.argv[1], 'wb').write(taken_table())
open(sys.argv[2], 'w').write(''.join('\"' + ''.join(f'\\\\x{b:02x}' for b in t) + '\"\n' for t in TOKENS['core']))
" "$work/taken.bin" "$work/tokens.dict"
export SERVOSHARK_TAKEN="$work/taken.bin"
"$work/core_fuzz" -max_total_time="$seconds" -max_len=4096 -timeout=10 -print_final_stats=1 \
    -dict="$work/tokens.dict" -artifact_prefix="$corpus/crash-" "$work/found" "$corpus"
"$work/core_fuzz" -merge=1 -max_len=4096 "$corpus" "$work/found" 2>/dev/null
echo "corpus: $(ls "$corpus" | wc -l) files"
