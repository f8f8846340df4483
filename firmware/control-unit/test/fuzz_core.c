/* Bounded fuzz driver for the control-unit core (built by tests/_cu_core.py with
 * -fsanitize=address,undefined -fno-sanitize-recover=all; run by tests/test_firmware_core.py).
 *
 * usage: fuzz_core SEED ITERATIONS   (prints "key value" lines; exits non-zero on any finding)
 *        fuzz_core selftest          (feeds one forbidden chain write: must fail)
 *
 * Each iteration boots a core with a random configuration (protocol, 0..17 chains,
 * resync, timer) and drives it with random, generated and mutated BLE writes (direct
 * and through the queue), serial bytes in random pieces, polls at random times (the
 * millisecond counter wraps) and disconnects. Every chain write is checked: a chain the
 * board has; a sweep of stops 0..63, a stop, or a start + data byte; JSON unit < 30.
 */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "cu_core.h"

static uint64_t rng = 88172645463325252ULL;

static uint32_t rnd(void) {
    rng ^= rng << 13;
    rng ^= rng >> 7;
    rng ^= rng << 17;
    return (uint32_t)(rng >> 11);
}

static uint32_t below(uint32_t n) { return n ? rnd() % n : 0; }

typedef struct {
    uint8_t chains;
    uint8_t protocol;
    uint8_t serial; /* this iteration feeds serial bytes (always slots, any unit) */
    int lock_depth;
    unsigned long partial, events;
} fuzz_ctx;

static void fail(const char *what, unsigned a, unsigned b) {
    fprintf(stderr, "fuzz finding: %s (%u, %u)\n", what, a, b);
    abort();
}

static void on_write(void *vctx, uint8_t chain, const uint8_t *d, size_t n) {
    fuzz_ctx *ctx = (fuzz_ctx *)vctx;
    if (chain >= ctx->chains) fail("bad chain write: chain the board does not have", chain, ctx->chains);
    if (n == CU_MAX_ADDRESS + 1) {
        for (size_t a = 0; a < n; ++a)
            if (d[a] != (uint8_t)(a << 1)) fail("bad chain write: sweep byte", (unsigned)a, d[a]);
    } else if (n == 1) {
        if (d[0] & 0x81) fail("bad chain write: stop byte", chain, d[0]);
    } else if (n == 2) {
        if ((d[0] & 0x81) != 0x01 || !(d[1] & 0x80)) fail("bad chain write: start", d[0], d[1]);
    } else {
        fail("bad chain write: length", chain, (unsigned)n);
    }
    if (ctx->protocol == CU_PROTO_JSON && !ctx->serial && n <= 2 && (d[0] >> 1) >= CU_JSON_PER_CHAIN)
        fail("bad chain write: JSON unit >= 30", chain, d[0]);
}

static void on_event(void *vctx, const cu_event *ev) {
    fuzz_ctx *ctx = (fuzz_ctx *)vctx;
    uint8_t packed[CU_EVENT_SIZE];
    if (ev->code < CU_EV_BOOT || ev->code > CU_EV_DISCONNECT) fail("event code", ev->code, 0);
    if (ev->reason > CU_R_SERIAL || ev->field > CU_F_WAVE) fail("event reason/field", ev->reason, ev->field);
    if ((ev->code == CU_EV_REFUSED || ev->code == CU_EV_PARTIAL) && ev->reason == CU_R_NONE)
        fail("refusal without a reason", ev->code, 0);
    if (ev->code == CU_EV_PARTIAL) ctx->partial++;
    cu_event_pack(ev, packed);
    ctx->events++;
}

static void on_lock(void *vctx, int take) {
    fuzz_ctx *ctx = (fuzz_ctx *)vctx;
    ctx->lock_depth += take ? 1 : -1;
    if (ctx->lock_depth != 0 && ctx->lock_depth != 1) fail("lock nesting", (unsigned)ctx->lock_depth, 0);
}

/* ------------------------------------------------------------------ input generators */

typedef struct {
    uint8_t b[CU_WRITE_MAX + 64];
    size_t n;
} buf_t;

static void put(buf_t *o, const char *s) {
    size_t k = strlen(s);
    if (o->n + k > sizeof o->b) k = sizeof o->b - o->n;
    memcpy(o->b + o->n, s, k);
    o->n += k;
}

static void put_ws(buf_t *o) {
    static const char *ws[] = {"", "", " ", "\t", "\r", "  "};
    put(o, ws[below(6)]);
}

static void put_int(buf_t *o, long long v) {
    char tmp[32];
    snprintf(tmp, sizeof tmp, "%lld", v);
    put(o, tmp);
}

static void put_value(buf_t *o, int depth) {
    static const char *odd[] = {"true", "false", "null", "\"x\"", "\"a\\\"b\\\\\"", "\"\\u00e9\"", "1.5",
                                "-0", "2e3", "1E-2", "99999999999999999999999", "\"3\"", "[]", "{}"};
    switch (below(depth > 3 ? 3 : 5)) {
    case 0: put_int(o, (long long)below(20) - 2); break;
    case 1: put_int(o, (long long)below(600) - 50); break;
    case 2: put(o, odd[below(sizeof odd / sizeof *odd)]); break;
    case 3:
        put(o, "[");
        for (uint32_t k = below(3); k; --k) {
            put_value(o, depth + 1);
            if (k > 1) put(o, ",");
        }
        put(o, "]");
        break;
    default:
        put(o, "{\"k\":");
        put_value(o, depth + 1);
        put(o, "}");
    }
}

static void gen_json(buf_t *o) {
    static const char *keys[] = {"addr", "mode", "duty", "freq", "wave", "x", "ADDR", "addr\\u0000"};
    uint32_t objects = 1 + below(10);
    for (uint32_t j = 0; j < objects; ++j) {
        uint32_t fields = below(2) ? 5 : below(7);
        put_ws(o);
        put(o, "{");
        for (uint32_t f = 0; f < fields; ++f) {
            uint32_t k = below(24);
            put_ws(o);
            put(o, "\"");
            put(o, keys[k < 21 ? f % 5 : k - 16]);
            put(o, "\"");
            put_ws(o);
            put(o, ":");
            put_ws(o);
            if (below(4)) {
                static const long long hi[] = {260, 2, 16, 4, 2};
                put_int(o, (long long)below((uint32_t)hi[f % 5] + (below(10) == 0)) - (below(20) == 0));
            } else {
                put_value(o, 0);
            }
            if (f + 1 < fields) put(o, ",");
        }
        put_ws(o);
        put(o, "}");
        put_ws(o);
        if (j + 1 < objects) put(o, below(8) ? "\n" : "\n\n");
    }
}

static void gen_slots(buf_t *o) {
    uint32_t slots = below(25);
    for (uint32_t i = 0; i < slots && o->n + 3 <= sizeof o->b; ++i) {
        if (below(6) == 0) {
            o->b[o->n++] = 0xFF;
            o->b[o->n++] = 0xFF;
            o->b[o->n++] = 0xFF;
        } else {
            o->b[o->n++] = (uint8_t)((below(16) << 2) | below(2));
            o->b[o->n++] = (uint8_t)(0x40 | below(64));
            o->b[o->n++] = (uint8_t)(0x80 | below(128));
        }
    }
}

static void gen(buf_t *o) {
    o->n = 0;
    switch (below(4)) {
    case 0:
        o->n = below(sizeof o->b + 1);
        for (size_t i = 0; i < o->n; ++i) o->b[i] = (uint8_t)rnd();
        break;
    case 1: gen_slots(o); break;
    default: gen_json(o);
    }
    for (uint32_t m = below(3) ? 0 : 1 + below(4); m; --m) { /* mutate */
        size_t at = below((uint32_t)o->n + 1);
        switch (below(3)) {
        case 0:
            if (at < o->n) o->b[at] ^= (uint8_t)(1u << below(8));
            break;
        case 1: o->n = at; break; /* truncate */
        default:
            if (o->n < sizeof o->b) {
                memmove(o->b + at + 1, o->b + at, o->n - at);
                o->b[at] = (uint8_t)rnd();
                o->n++;
            }
        }
    }
}

/* ------------------------------------------------------------------ driver */

static void selftest(void) {
    fuzz_ctx ctx;
    uint8_t stop = 0;
    memset(&ctx, 0, sizeof ctx);
    ctx.chains = 4;
    on_write(&ctx, 5, &stop, 1); /* chain 5 on a 4-chain board: must be caught */
}

int main(int argc, char **argv) {
    static cu_state s;
    unsigned long iterations, json_exec = 0, json_ref = 0, slot_exec = 0, slot_ref = 0, serial_exec = 0,
                              qref = 0, trips = 0, partial = 0, events = 0;
    buf_t in;
    if (argc == 2 && strcmp(argv[1], "selftest") == 0) {
        selftest();
        return 0;
    }
    if (argc != 3) {
        fprintf(stderr, "usage: %s SEED ITERATIONS | selftest\n", argv[0]);
        return 2;
    }
    rng ^= strtoull(argv[1], NULL, 10) * 0x9E3779B97F4A7C15ULL;
    iterations = strtoul(argv[2], NULL, 10);
    for (unsigned long it = 0; it < iterations; ++it) {
        fuzz_ctx ctx;
        cu_config cfg;
        cu_hooks hooks;
        uint32_t now = below(4) ? rnd() : 0xFFFFFFFFu - below(5000);
        uint32_t actions = 1 + below(20);
        memset(&ctx, 0, sizeof ctx);
        cu_default_config(&cfg);
        cfg.protocol = (uint8_t)below(2);
        cfg.chain_count = (uint8_t)below(18);
        cfg.serial_resync = (uint8_t)below(2);
        cfg.watchdog_ms = below(3) ? below(3000) : 0;
        cfg.serial_gap_ms = below(5);
        ctx.chains = (cfg.chain_count >= 1 && cfg.chain_count <= CU_MAX_CHAINS) ? cfg.chain_count : CU_MAX_CHAINS;
        ctx.protocol = cfg.protocol;
        ctx.serial = (uint8_t)below(2);
        hooks.write = on_write;
        hooks.event = on_event;
        hooks.lock = on_lock;
        hooks.ctx = &ctx;
        cu_init(&s, &cfg, &hooks, now);
        for (uint32_t a = 0; a < actions; ++a) {
            cu_stats before = *cu_get_stats(&s);
            const cu_stats *after;
            now += below(8) ? below(50) : below(4000);
            switch (below(6)) {
            case 0:
            case 1:
                gen(&in);
                cu_ble_write(&s, in.b, in.n, now);
                break;
            case 2: /* a burst through the queue, then one poll */
                for (uint32_t k = 1 + below(CU_QUEUE_LEN + 3); k; --k) {
                    gen(&in);
                    cu_ble_receive(&s, in.b, below(40) ? in.n : CU_WRITE_MAX + 1 + below(100));
                }
                cu_poll(&s, now);
                break;
            case 3: {
                if (!ctx.serial) break;
                gen_slots(&in);
                if (below(2)) gen(&in);
                for (size_t i = 0; i < in.n;) {
                    size_t piece = 1 + below(80);
                    if (piece > in.n - i) piece = in.n - i;
                    cu_serial_input(&s, in.b + i, piece, now);
                    i += piece;
                    if (below(4) == 0) now += below(4);
                }
                break;
            }
            case 4: cu_poll(&s, now); break;
            default:
                if (below(4) == 0) cu_disconnect(&s, now);
                else cu_poll(&s, now + below(5000));
            }
            after = cu_get_stats(&s);
            if (ctx.lock_depth) fail("lock held after a call", (unsigned)ctx.lock_depth, 0);
            if (after->commands < before.commands) fail("commands went down", 0, 0);
            if (ctx.serial) {
                serial_exec += after->commands - before.commands;
            } else if (cfg.protocol == CU_PROTO_JSON) {
                json_exec += after->commands - before.commands;
                json_ref += after->refused_cmds - before.refused_cmds;
            } else {
                slot_exec += after->commands - before.commands;
                slot_ref += after->refused_cmds - before.refused_cmds;
            }
        }
        cu_poll(&s, now + 10);
        qref += cu_get_stats(&s)->queue_refused;
        trips += cu_get_stats(&s)->watchdog_trips;
        partial += ctx.partial;
        events += ctx.events;
    }
    printf("iterations %lu\njson_executed %lu\njson_refused %lu\nslots_executed %lu\nslots_refused %lu\n"
           "serial_executed %lu\nqueue_refused %lu\nwatchdog_trips %lu\npartial_events %lu\nevents %lu\n",
           iterations, json_exec, json_ref, slot_exec, slot_ref, serial_exec, qref, trips, partial, events);
    return 0;
}
