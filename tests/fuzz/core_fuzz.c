/* libFuzzer harness for the plain C of analyzer/_core.c, under AddressSanitizer and UBSan.
 *
 * Run it with tests/fuzz/core_asan.sh [SECONDS]: it builds this with
 * `clang -fsanitize=fuzzer,address,undefined`, writes the splitter's real length table for
 * SERVOSHARK_TAKEN, and fuzzes from tests/fuzz/corpus/core/, merging back what adds coverage.
 *
 * An input is read as tests/fuzz/targets.py's core_args reads it (so the corpus is shared
 * with the atheris target, which compares these functions with their Python twins): byte 0's
 * bit 0 is the byte order, byte 1 picks pos, byte 2 is the limit, the rest is scanned. Here
 * the results are held to what they promise; a broken promise aborts.
 */
#define SERVOSHARK_CORE_ONLY
#include "../../analyzer/_core.c"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

static uint8_t taken[SS_TAKEN_SIZE];
static volatile unsigned sink;  /* the sums go here, so that no read is optimised away */

#define CHECK(cond)                                                             \
    do {                                                                        \
        if (!(cond)) {                                                          \
            fprintf(stderr, "core_fuzz: broken: %s (line %d)\n", #cond, __LINE__); \
            abort();                                                            \
        }                                                                       \
    } while (0)

int LLVMFuzzerInitialize(int *argc, char ***argv)
{
    const char *path = getenv("SERVOSHARK_TAKEN");
    FILE *f;

    (void)argc;
    (void)argv;
    if (path == NULL) {
        memset(taken, 1, sizeof taken);  /* every length taken: only the checksum decides */
        return 0;
    }
    f = fopen(path, "rb");
    if (f == NULL || fread(taken, 1, sizeof taken, f) != sizeof taken || fgetc(f) != EOF) {
        fprintf(stderr, "core_fuzz: SERVOSHARK_TAKEN=%s is not a %u-byte table\n", path, SS_TAKEN_SIZE);
        exit(2);
    }
    fclose(f);
    return 0;
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
    uint8_t *buf;
    size_t n, pos, h, end, at, length, taken_blocks = 0, limit;
    unsigned sum = 0;
    ss_packet p;
    int big;

    if (size < 3)
        return 0;
    n = size - 3;
    big = data[0] & 1;
    pos = data[1] % (n + 1);
    limit = data[2];
    /* A buffer of exactly n bytes of its own: a read before it or past it is caught. */
    buf = malloc(n ? n : 1);
    CHECK(buf != NULL);
    memcpy(buf, data + 3, n);

    for (h = pos; (end = ss_frame_end(buf, n, h, taken)) != 0; h = end) {
        CHECK(end > h && end <= n && end - h == 5u + buf[h + 3]);
        CHECK(ss_checksum(buf + h, end - h - 1) == buf[end - 1]);
    }

    for (at = pos; taken_blocks < limit && (length = ss_epb_next(buf, n, at, big, &p)) != 0; at += length) {
        CHECK(length >= SS_EPB_MIN && length % 4 == 0 && length <= n - at);
        CHECK(p.data == at + SS_EPB_DATA && p.captured <= length - SS_EPB_MIN);
        sum += ss_checksum(buf + p.data, p.captured);  /* every byte of the packet is read */
        taken_blocks++;
    }
    CHECK(at <= n);

    sum += ss_checksum(buf, n);
    free(buf);
    sink = sum;
    return 0;
}
