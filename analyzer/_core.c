/* analyzer._core: the compiled twins of analyzer/core.py's py_frame_ends, py_epb_scan and
 * py_checksum, which define what these do (see that module's docstring).
 *
 * The parsing is plain C over (pointer, length) with no Python in it, so that a fuzz harness
 * can call it directly: compiled with SERVOSHARK_CORE_ONLY defined, this file is that part
 * alone (tests/fuzz/core_fuzz.c includes it so). The bytes are untrusted: every read is
 * checked against the length first, and every sum of offsets is written so that it cannot
 * overflow.
 */
#ifndef SERVOSHARK_CORE_ONLY
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#endif

#include <stddef.h>
#include <stdint.h>
#include <string.h>

#include "_envelope.h" /* the packet envelope, from dissectors/envelope.py */

#define SS_TAKEN_SIZE 131072u     /* [row][cmd_id][length], row 0 commands, row 1 responses */
#define SS_EPB 6u                 /* Enhanced Packet Block */
#define SS_EPB_MIN 32u            /* type, length, interface, two time words, two lengths, length */
#define SS_EPB_DATA 28u           /* where its packet data starts */
#define SS_MAX_BLOCK (16u << 20)  /* the reader's limit for a block */
#define SS_OPT_CUSTOM 2989u       /* pcapng's custom option, binary and copyable */

/* The end of the fast-path frame at h (always > h), or 0 where there is none. */
static unsigned ss_checksum(const uint8_t *d, size_t n)
{
    unsigned sum = 0;
    size_t i;

    for (i = 0; i < n; i++)
        sum += d[i];
    return sum % SS_MODULUS;
}

/* The end of the fast-path frame at h (always > h), or 0 where there is none. */
static size_t ss_frame_end(const uint8_t *d, size_t n, size_t h, const uint8_t *taken)
{
    size_t row, length;

    if (h > n || n - h < SS_HEAD)
        return 0;
    if (d[h] == SS_COMMAND_0 && d[h + 1] == SS_COMMAND_1)
        row = 0;
    else if (d[h] == SS_RESPONSE_0 && d[h + 1] == SS_RESPONSE_1)
        row = 65536;
    else
        return 0;
    length = d[h + 3];
    if (n - h < SS_HEAD + 1 + length)
        return 0;
    if (!taken[row + ((size_t)d[h + 2] << 8) + length])
        return 0;
    if (ss_checksum(d + h, SS_HEAD + length) != d[h + SS_HEAD + length])
        return 0;
    return h + SS_HEAD + 1 + length;
}

static uint32_t ss_word(const uint8_t *p, int big)
{
    return big ? (uint32_t)p[0] << 24 | (uint32_t)p[1] << 16 | (uint32_t)p[2] << 8 | p[3]
               : (uint32_t)p[3] << 24 | (uint32_t)p[2] << 16 | (uint32_t)p[1] << 8 | p[0];
}

static unsigned ss_half(const uint8_t *p, int big)
{
    return big ? (unsigned)p[0] << 8 | p[1] : (unsigned)p[1] << 8 | p[0];
}

typedef struct {
    uint32_t iface;
    uint64_t ts;       /* (high << 32) | low */
    size_t data;       /* offset of the packet data in the buffer */
    size_t captured;   /* its length */
} ss_packet;

/* The length of the EPB at pos, its fields in *out; 0 where there is none to take. */
static size_t ss_epb_next(const uint8_t *b, size_t n, size_t pos, int big, ss_packet *out)
{
    uint32_t length, captured, opts;

    if (pos > n || n - pos < SS_EPB_MIN)
        return 0;
    if (ss_word(b + pos, big) != SS_EPB)
        return 0;
    length = ss_word(b + pos + 4, big);
    if (length < SS_EPB_MIN || length % 4 || length > SS_MAX_BLOCK || length > n - pos)
        return 0;
    if (ss_word(b + pos + length - 4, big) != length)
        return 0;
    captured = ss_word(b + pos + 20, big);
    if (captured > length - SS_EPB_MIN || ss_word(b + pos + 24, big) > captured)
        return 0;  /* a packet cut by a snaplen is the reader's careful path's to say */
    opts = SS_EPB_DATA + (captured + 3u) / 4u * 4u;
    if (opts + 8u <= length && ss_half(b + pos + opts, big) == SS_OPT_CUSTOM)
        return 0;  /* a time's bounds in a custom option: the careful path reads them */
    out->iface = ss_word(b + pos + 8, big);
    out->ts = (uint64_t)ss_word(b + pos + 12, big) << 32 | ss_word(b + pos + 16, big);
    out->data = pos + SS_EPB_DATA;
    out->captured = captured;
    return length;
}

#ifndef SERVOSHARK_CORE_ONLY

/* An index argument: its int (for the messages, as the Python twin words them) and its value,
 * clipped to the Py_ssize_t range (beyond it, it is out of range anyway). */
static PyObject *ss_index(PyObject *arg, Py_ssize_t *value)
{
    PyObject *number = PyNumber_Index(arg);

    if (number != NULL)
        *value = PyNumber_AsSsize_t(number, NULL);
    return number;
}

static int ss_nargs(const char *name, Py_ssize_t nargs, Py_ssize_t want)
{
    if (nargs == want)
        return 0;
    PyErr_Format(PyExc_TypeError, "%s() takes %zd positional arguments but %zd were given", name, want, nargs);
    return -1;
}

static PyObject *frame_ends(PyObject *module, PyObject *const *args, Py_ssize_t nargs)
{
    Py_buffer data, taken;
    PyObject *pos_obj, *ends = NULL, *end_obj;
    Py_ssize_t pos;
    size_t h, end;

    (void)module;
    if (ss_nargs("frame_ends", nargs, 3) < 0)
        return NULL;
    if (PyObject_GetBuffer(args[0], &data, PyBUF_SIMPLE) < 0)
        return NULL;
    if ((pos_obj = ss_index(args[1], &pos)) == NULL)
        goto release_data;
    if (pos < 0 || pos > data.len) {
        PyErr_Format(PyExc_ValueError, "pos %S is outside the data (0 to %zd)", pos_obj, data.len);
        goto release_pos;
    }
    if (PyObject_GetBuffer(args[2], &taken, PyBUF_SIMPLE) < 0)
        goto release_pos;
    if (taken.len != SS_TAKEN_SIZE) {
        PyErr_Format(PyExc_ValueError, "taken must be %u bytes, not %zd", SS_TAKEN_SIZE, taken.len);
        goto release_taken;
    }
    if ((ends = PyList_New(0)) == NULL)
        goto release_taken;
    h = (size_t)pos;
    while ((end = ss_frame_end(data.buf, (size_t)data.len, h, taken.buf)) != 0) {
        if ((end_obj = PyLong_FromSize_t(end)) == NULL || PyList_Append(ends, end_obj) < 0) {
            Py_XDECREF(end_obj);
            Py_CLEAR(ends);
            break;
        }
        Py_DECREF(end_obj);
        h = end;
    }
release_taken:
    PyBuffer_Release(&taken);
release_pos:
    Py_DECREF(pos_obj);
release_data:
    PyBuffer_Release(&data);
    return ends;
}

/* (interface id, timestamp, packet data), built by hand: Py_BuildValue, parsing its format for
 * each packet, cost a third of the scan. */
static PyObject *ss_packet_tuple(const ss_packet *p, const void *buf)
{
    PyObject *t = PyTuple_New(3), *item;

    if (t == NULL)
        return NULL;
    if ((item = PyLong_FromUnsignedLong(p->iface)) == NULL)
        goto fail;
    PyTuple_SET_ITEM(t, 0, item);
    if ((item = PyLong_FromUnsignedLongLong(p->ts)) == NULL)
        goto fail;
    PyTuple_SET_ITEM(t, 1, item);
    if ((item = PyBytes_FromStringAndSize((const char *)buf + p->data, (Py_ssize_t)p->captured)) == NULL)
        goto fail;
    PyTuple_SET_ITEM(t, 2, item);
    return t;
fail:
    Py_DECREF(t);  /* the items not set are NULL, which a tuple's dealloc skips */
    return NULL;
}

static PyObject *epb_scan(PyObject *module, PyObject *const *args, Py_ssize_t nargs)
{
    Py_buffer buf;
    PyObject *pos_obj, *limit_obj = NULL, *packets = NULL, *packet, *result = NULL;
    Py_ssize_t pos, limit, taken = 0;
    size_t at, length;
    ss_packet p;
    int big;

    (void)module;
    if (ss_nargs("epb_scan", nargs, 4) < 0)
        return NULL;
    if (PyObject_GetBuffer(args[0], &buf, PyBUF_SIMPLE) < 0)
        return NULL;
    if ((pos_obj = ss_index(args[1], &pos)) == NULL)
        goto release_buf;
    if ((limit_obj = ss_index(args[3], &limit)) == NULL)
        goto release_pos;
    if (pos < 0 || pos > buf.len) {
        PyErr_Format(PyExc_ValueError, "pos %S is outside the buffer (0 to %zd)", pos_obj, buf.len);
        goto release_limit;
    }
    if (limit < 0) {
        PyErr_Format(PyExc_ValueError, "limit %S is negative", limit_obj);
        goto release_limit;
    }
    if ((big = PyObject_IsTrue(args[2])) < 0)
        goto release_limit;
    if ((packets = PyList_New(0)) == NULL)
        goto release_limit;
    at = (size_t)pos;
    while (taken < limit && (length = ss_epb_next(buf.buf, (size_t)buf.len, at, big, &p)) != 0) {
        if ((packet = ss_packet_tuple(&p, buf.buf)) == NULL || PyList_Append(packets, packet) < 0) {
            Py_XDECREF(packet);
            goto release_packets;
        }
        Py_DECREF(packet);
        taken++;
        at += length;
    }
    result = Py_BuildValue("(Nn)", packets, (Py_ssize_t)at);
    packets = NULL;  /* "N" took it, or dropped it on failure */
release_packets:
    Py_XDECREF(packets);
release_limit:
    Py_DECREF(limit_obj);
release_pos:
    Py_DECREF(pos_obj);
release_buf:
    PyBuffer_Release(&buf);
    return result;
}

#ifndef _WIN32
#include <errno.h>
#include <sys/ioctl.h>
#include <sys/select.h>
#include <time.h>
#include <unistd.h>

#define SS_READ_SIZE 65536

static long long ss_now(void)
{
    struct timespec ts;

    clock_gettime(CLOCK_MONOTONIC, &ts);  /* time.monotonic_ns()'s clock */
    return (long long)ts.tv_sec * 1000000000LL + ts.tv_nsec;
}

/* read_stamped's loop, with no Python in it: it runs with the GIL released, so that a stamp is
 * the read's own time, not the time the thread got the interpreter back. Returns the bytes read,
 * 0 when wait_ns passed with none or the port said it had some and had none (t1 tells), or -1
 * with errno. */
static ssize_t ss_read_stamped(int fd, long long poll_ns, long long wait_ns, char *buf, long long *quiet,
                               long long *t1, long long *t2)
{
    long long start = ss_now(), tb;
    fd_set set;
    struct timeval tv;
    ssize_t n;
    int r, waiting;

    for (;;) {
        tb = ss_now();
        FD_ZERO(&set);
        FD_SET(fd, &set);
        tv.tv_sec = (time_t)(poll_ns / 1000000000LL);
        tv.tv_usec = (suseconds_t)(poll_ns % 1000000000LL / 1000);
        r = select(fd + 1, &set, NULL, NULL, &tv);
        if (r < 0) {
            if (errno == EINTR)
                continue;
            return -1;
        }
        if (r == 0) {
            if (ioctl(fd, FIONREAD, &waiting) == 0 && waiting > 0)
                continue;  /* a wait that ended with bytes there after all (see the Python twin) */
            *quiet = tb + poll_ns;  /* the wait ended no earlier, with the port still empty */
            if (ss_now() - start >= wait_ns)
                return 0;
            continue;
        }
        *t1 = ss_now();
        n = read(fd, buf, SS_READ_SIZE);
        *t2 = ss_now();
        if (n < 0 && (errno == EAGAIN || errno == EWOULDBLOCK || errno == EINTR))
            continue;  /* taken by another reader of the port between the select and the read */
        return n;
    }
}

static PyObject *read_stamped(PyObject *module, PyObject *const *args, Py_ssize_t nargs)
{
    long long poll_ns, wait_ns, quiet = -1, t1 = 0, t2 = 0;
    long fd;
    ssize_t n;
    char *buf;
    PyObject *result;

    (void)module;
    if (ss_nargs("read_stamped", nargs, 3) < 0)
        return NULL;
    fd = PyLong_AsLong(args[0]);
    poll_ns = PyLong_AsLongLong(args[1]);
    wait_ns = PyLong_AsLongLong(args[2]);
    if (PyErr_Occurred())
        return NULL;
    if (fd < 0 || fd >= FD_SETSIZE) {
        PyErr_Format(PyExc_ValueError, "file descriptor %ld is out of range for select()", fd);
        return NULL;
    }
    if (poll_ns <= 0 || wait_ns < 0) {
        PyErr_SetString(PyExc_ValueError, "poll_ns must be positive and wait_ns not negative");
        return NULL;
    }
    if ((buf = PyMem_RawMalloc(SS_READ_SIZE)) == NULL)
        return PyErr_NoMemory();
    Py_BEGIN_ALLOW_THREADS
    n = ss_read_stamped((int)fd, poll_ns, wait_ns, buf, &quiet, &t1, &t2);
    Py_END_ALLOW_THREADS
    if (n < 0) {
        PyMem_RawFree(buf);
        return PyErr_SetFromErrno(PyExc_OSError);
    }
    result = Py_BuildValue("(y#LLL)", buf, (Py_ssize_t)n, quiet, t1, t2);
    PyMem_RawFree(buf);
    return result;
}
#endif

static PyObject *checksum(PyObject *module, PyObject *arg)
{
    Py_buffer data;
    unsigned sum;

    (void)module;
    if (PyObject_GetBuffer(arg, &data, PyBUF_SIMPLE) < 0)
        return NULL;
    sum = ss_checksum(data.buf, (size_t)data.len);
    PyBuffer_Release(&data);
    return PyLong_FromUnsignedLong(sum);
}

/* -- the plain lane (analyzer/lane.py) ----------------------------------------------------- */

#define SS_PLAIN_ROW 32u        /* a cmd_id's entry in the plain table (lane.plain_table) */
#define SS_LANE_PARAMS 12
#define SS_U32 0xFFFFFFFFLL
#define SS_I32 0x7FFFFFFFLL

typedef struct {
    long long channel, ch, lat_ch, timeout, lat_max, int_min, int_max, floor, has_prev, prev_t, base, i;
} ss_lane;

typedef struct {  /* one chunk's parts, as the lane reads them */
    const uint8_t *d;
    size_t n;
    long long t;
} ss_chunk;


/* A chunk the lane can take: a tuple of model.Chunk's fields, bytes on the lane's channel, not a
 * start stamp, no serial read's bounds, no frame's own bounds, a time. 0: no; -1: an error. */
static int ss_lane_chunk(PyObject *c, long long channel, ss_chunk *out)
{
    PyObject *t, *data, *ch;
    int overflow;

    if (!PyTuple_Check(c) || PyTuple_GET_SIZE(c) < 7)
        return 0;
    t = PyTuple_GET_ITEM(c, 0);
    data = PyTuple_GET_ITEM(c, 1);
    ch = PyTuple_GET_ITEM(c, 2);
    if (!PyLong_Check(t) || !PyBytes_CheckExact(data) || !PyLong_Check(ch)
            || PyTuple_GET_ITEM(c, 3) != Py_False || PyTuple_GET_ITEM(c, 4) != Py_None
            || PyTuple_GET_ITEM(c, 6) != Py_None)
        return 0;
    if (PyLong_AsLongLongAndOverflow(ch, &overflow) != channel || overflow)
        return 0;
    out->t = PyLong_AsLongLongAndOverflow(t, &overflow);
    if (overflow || (out->t == -1 && PyErr_Occurred()))
        return overflow ? 0 : -1;
    out->d = (const uint8_t *)PyBytes_AS_STRING(data);
    out->n = (size_t)PyBytes_GET_SIZE(data);
    return 1;
}

/* One whole fast-path frame (ss_frame_end) of the kind whose header starts with h0, of this size. */
static int ss_lane_frame(const ss_chunk *c, int h0, size_t size, const uint8_t *taken)
{
    return c->n == size && c->d[0] == h0 && ss_frame_end(c->d, c->n, 0, taken) == c->n;
}

typedef struct {
    char *buf;
    size_t len, cap;
} ss_out;

static int ss_put(ss_out *o, const void *v, size_t size)
{
    if (o->len + size > o->cap) {
        size_t cap = o->cap ? o->cap * 2 : 4096;
        char *b;
        while (cap < o->len + size)
            cap *= 2;
        if ((b = PyMem_Realloc(o->buf, cap)) == NULL) {
            PyErr_NoMemory();
            return -1;
        }
        o->buf = b;
        o->cap = cap;
    }
    memcpy(o->buf + o->len, v, size);
    o->len += size;
    return 0;
}

enum { C_OFFSET, C_SIZE, C_T, C_DUR, C_CMD, C_SERVO, C_LENGTH, C_LATENCY, C_INTERVAL, C_PAIR, C_COLUMNS };

static PyObject *lane_pairs(PyObject *module, PyObject *const *args, Py_ssize_t nargs)
{
    PyObject *chunks, *ask, *answer = NULL, *result = NULL, *cols = NULL;
    Py_buffer plain, taken;
    ss_lane p;
    long long *fields = &p.channel, room, k = 0, fit = -1, crowded = 0, reads = 0, end = -1;
    int ended = 0, ok, c;
    ss_out out[C_COLUMNS];

    (void)module;
    if (ss_nargs("lane_pairs", nargs, 6) < 0)
        return NULL;
    chunks = args[0];
    if (!PyIter_Check(chunks)) {
        PyErr_SetString(PyExc_TypeError, "chunks must be an iterator");
        return NULL;
    }
    if (!PyTuple_Check(args[4]) || PyTuple_GET_SIZE(args[4]) != SS_LANE_PARAMS) {
        PyErr_Format(PyExc_TypeError, "params must be a tuple of %d ints", SS_LANE_PARAMS);
        return NULL;
    }
    for (c = 0; c < SS_LANE_PARAMS; c++) {
        fields[c] = PyLong_AsLongLong(PyTuple_GET_ITEM(args[4], c));
        if (fields[c] == -1 && PyErr_Occurred())
            return NULL;
    }
    room = PyLong_AsLongLong(args[5]);
    if (room == -1 && PyErr_Occurred())
        return NULL;
    if (PyObject_GetBuffer(args[2], &plain, PyBUF_SIMPLE) < 0)
        return NULL;
    if (plain.len != 256 * SS_PLAIN_ROW) {
        PyErr_Format(PyExc_ValueError, "plain must be %u bytes, not %zd", 256 * SS_PLAIN_ROW, plain.len);
        PyBuffer_Release(&plain);
        return NULL;
    }
    if (PyObject_GetBuffer(args[3], &taken, PyBUF_SIMPLE) < 0) {
        PyBuffer_Release(&plain);
        return NULL;
    }
    if (taken.len != SS_TAKEN_SIZE) {
        PyErr_Format(PyExc_ValueError, "taken must be %u bytes, not %zd", SS_TAKEN_SIZE, taken.len);
        PyBuffer_Release(&taken);
        PyBuffer_Release(&plain);
        return NULL;
    }
    memset(out, 0, sizeof out);
    ask = args[1];
    Py_INCREF(ask);
    while (k < room) {
        ss_chunk q, a;
        const uint8_t *row;
        long long t, rt, lat, interval = 0, f;
        int32_t v32;
        uint32_t u32;
        int16_t v16;
        int64_t v64;
        unsigned g;

        if ((ok = ss_lane_chunk(ask, p.channel, &q)) <= 0) {
            if (ok < 0)
                goto fail;
            break;
        }
        if (q.n < SS_OVERHEAD || q.t < p.floor)
            break;
        row = (const uint8_t *)plain.buf + q.d[2] * SS_PLAIN_ROW;
        if (!ss_half(row, 0) || !ss_lane_frame(&q, SS_COMMAND_0, ss_half(row, 0), taken.buf) || q.d[SS_HEAD] == SS_BROADCAST)
            break;
        t = q.t - (long long)(q.n - 1) * p.ch;
        if (t < p.floor)
            t = p.floor;
        if (p.has_prev) {
            interval = t - p.prev_t;
            if (interval < p.int_min || interval > p.int_max || interval + 1 >= SS_I32)
                break;
        }
        if ((answer = PyIter_Next(chunks)) == NULL) {
            if (PyErr_Occurred())
                goto fail;
            break;  /* the chunks ended after the question: it takes the careful path */
        }
        if ((ok = ss_lane_chunk(answer, p.channel, &a)) <= 0) {
            if (ok < 0)
                goto fail;
            break;
        }
        if (a.t < q.t || !ss_lane_frame(&a, SS_RESPONSE_0, ss_half(row + 2, 0), taken.buf) || a.d[2] != q.d[2]
                || a.d[SS_HEAD] != q.d[SS_HEAD])
            break;
        for (g = 0; g < row[4]; g++) {  /* a rule's bits= in a field of the answer */
            const uint8_t *guard = row + 8 + 8 * g;
            size_t at = ss_half(guard, 0), width = guard[2];
            uint32_t value = width == 1 ? a.d[at] : width == 2 ? ss_half(a.d + at, 0) : ss_word(a.d + at, 0);
            if (value & ss_word(guard + 4, 0))
                break;
        }
        if (g < row[4])
            break;
        rt = a.t - (long long)(a.n - 1) * p.ch;
        if (rt < q.t)
            rt = q.t;
        lat = rt - p.lat_ch - q.t;
        if (lat < 0)
            lat = 0;
        if (rt > q.t + p.timeout || lat > p.lat_max || lat >= SS_I32 || q.t - t >= SS_U32 || a.t - rt >= SS_U32)
            break;
        /* Both plain: their rows, as FrameIndex.add and complete write them. */
        v64 = p.base;
        ok = ss_put(&out[C_OFFSET], &v64, 8);
        v64 = p.base + (long long)q.n;
        ok |= ss_put(&out[C_OFFSET], &v64, 8);
        u32 = (uint32_t)q.n;
        ok |= ss_put(&out[C_SIZE], &u32, 4);
        u32 = (uint32_t)a.n;
        ok |= ss_put(&out[C_SIZE], &u32, 4);
        v64 = t;
        ok |= ss_put(&out[C_T], &v64, 8);
        v64 = rt;
        ok |= ss_put(&out[C_T], &v64, 8);
        u32 = (uint32_t)(q.t - t);
        ok |= ss_put(&out[C_DUR], &u32, 4);
        u32 = (uint32_t)(a.t - rt);
        ok |= ss_put(&out[C_DUR], &u32, 4);
        v16 = q.d[2];
        ok |= ss_put(&out[C_CMD], &v16, 2) | ss_put(&out[C_CMD], &v16, 2);
        v16 = q.d[SS_HEAD];
        ok |= ss_put(&out[C_SERVO], &v16, 2) | ss_put(&out[C_SERVO], &v16, 2);
        v32 = (int32_t)(q.n - SS_OVERHEAD);
        ok |= ss_put(&out[C_LENGTH], &v32, 4);
        v32 = (int32_t)(a.n - SS_OVERHEAD);
        ok |= ss_put(&out[C_LENGTH], &v32, 4);
        v32 = -1;
        ok |= ss_put(&out[C_LATENCY], &v32, 4);
        v32 = (int32_t)lat;
        ok |= ss_put(&out[C_LATENCY], &v32, 4);
        v32 = p.has_prev ? (int32_t)(interval + 1) : 0;
        ok |= ss_put(&out[C_INTERVAL], &v32, 4);
        v32 = 0;
        ok |= ss_put(&out[C_INTERVAL], &v32, 4);
        v32 = (int32_t)(p.i + 2);
        ok |= ss_put(&out[C_PAIR], &v32, 4);
        v32 = (int32_t)(p.i + 1);
        ok |= ss_put(&out[C_PAIR], &v32, 4);
        if (ok)
            goto fail;
        f = (q.t - p.floor) / (long long)q.n;  /* the read fits (Splitter._fit) */
        if (fit < 0 || f < fit)
            fit = f;
        crowded += f < p.ch;
        f = (a.t - q.t) / (long long)a.n;
        if (f < fit)
            fit = f;
        crowded += f < p.ch;
        reads += 2;
        if (a.t > end)
            end = a.t;
        p.has_prev = 1;
        p.prev_t = t;
        p.floor = a.t;
        p.base += (long long)(q.n + a.n);
        p.i += 2;
        k++;
        Py_CLEAR(answer);
        Py_DECREF(ask);
        if ((ask = PyIter_Next(chunks)) == NULL) {
            if (PyErr_Occurred())
                goto fail;
            ended = 1;
            break;
        }
    }
    if ((cols = PyTuple_New(C_COLUMNS)) == NULL)
        goto fail;
    for (c = 0; c < C_COLUMNS; c++) {
        PyObject *b = PyBytes_FromStringAndSize(out[c].buf ? out[c].buf : "", (Py_ssize_t)out[c].len);
        if (b == NULL)
            goto fail;
        PyTuple_SET_ITEM(cols, c, b);
    }
    result = Py_BuildValue("(LOOLLLLLLLiN)", k, ended ? Py_None : ask, answer ? answer : Py_None, p.floor,
                           p.prev_t, p.base, fit, crowded, reads, end, ended, cols);
    cols = NULL;  /* the result holds it (N) */
fail:
    Py_XDECREF(cols);
    if (!ended)
        Py_XDECREF(ask);
    Py_XDECREF(answer);
    for (c = 0; c < C_COLUMNS; c++)
        PyMem_Free(out[c].buf);
    PyBuffer_Release(&taken);
    PyBuffer_Release(&plain);
    return result;
}

static PyMethodDef methods[] = {
    {"frame_ends", (PyCFunction)(void (*)(void))frame_ends, METH_FASTCALL,
     "frame_ends(data, pos, taken, /)\n--\n\n"
     "The end offsets of the consecutive fast-path frames from data[pos] on (see analyzer.core)."},
    {"epb_scan", (PyCFunction)(void (*)(void))epb_scan, METH_FASTCALL,
     "epb_scan(buf, pos, big_endian, limit, /)\n--\n\n"
     "Up to limit consecutive pcapng Enhanced Packet Blocks from buf[pos] on (see analyzer.core)."},
    {"checksum", checksum, METH_O, "checksum(data, /)\n--\n\nThe checksum of data (dissectors/envelope.py)."},
    {"lane_pairs", (PyCFunction)(void (*)(void))lane_pairs, METH_FASTCALL,
     "lane_pairs(chunks, ask, plain, taken, params, room, /)\n--\n\n"
     "Up to room plain pairs from ask and the chunks after it, as columns (see analyzer.lane)."},
#ifndef _WIN32
    {"read_stamped", (PyCFunction)(void (*)(void))read_stamped, METH_FASTCALL,
     "read_stamped(fd, poll_ns, wait_ns, /)\n--\n\n"
     "One read of a port with its stamps, taken with the GIL released (see analyzer.core)."},
#endif
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "analyzer._core",
    "The compiled twins of analyzer.core's scans (frames, pcapng blocks, checksums).", 0, methods,
    NULL, NULL, NULL, NULL,
};

PyMODINIT_FUNC PyInit__core(void)
{
    return PyModuleDef_Init(&module);
}

#endif /* SERVOSHARK_CORE_ONLY */
