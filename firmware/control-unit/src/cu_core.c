/* aerohaptix control-unit core (see cu_core.h). */
#include "cu_core.h"

#include <string.h>

void cu_default_config(cu_config *cfg) {
    cfg->watchdog_ms = 2000;
    cfg->serial_gap_ms = 2;
    cfg->serial_resync = 1;
    cfg->protocol = CU_PROTO_JSON;
    cfg->chain_count = 8;
}

/* ------------------------------------------------------------------ hooks and chain output */

static void lock(cu_state *s, int take) {
    if (s->hooks.lock) s->hooks.lock(s->hooks.ctx, take);
}

static void emit(cu_state *s, const cu_event *ev) {
    if (s->hooks.event) s->hooks.event(s->hooks.ctx, ev);
}

static void chain_out(cu_state *s, uint8_t chain, const uint8_t *bytes, size_t n) {
    s->stats.chain_bytes += (uint32_t)n;
    if (s->hooks.write) s->hooks.write(s->hooks.ctx, chain, bytes, n);
}

static void start_unit(cu_state *s, uint8_t chain, uint8_t addr, uint8_t data) {
    uint8_t out[2];
    out[0] = (uint8_t)((addr << 1) | 1);
    out[1] = (uint8_t)(0x80 | (data & 0x7F));
    s->running[chain] |= (uint64_t)1 << addr;
    chain_out(s, chain, out, 2);
    s->stats.commands++;
}

static void stop_unit(cu_state *s, uint8_t chain, uint8_t addr) {
    uint8_t out = (uint8_t)(addr << 1);
    s->running[chain] &= ~((uint64_t)1 << addr);
    chain_out(s, chain, &out, 1);
    s->stats.commands++;
}

void cu_stop_all(cu_state *s) {
    uint8_t out[CU_MAX_ADDRESS + 1];
    for (int a = 0; a <= CU_MAX_ADDRESS; ++a) out[a] = (uint8_t)(a << 1);
    for (uint8_t c = 0; c < s->cfg.chain_count; ++c) {
        for (int r = 0; r < CU_STOP_REPEATS; ++r) chain_out(s, c, out, sizeof out);
        s->running[c] = 0;
    }
}

int cu_any_running(const cu_state *s) {
    if (s->unknown) return 1;
    for (int c = 0; c < CU_MAX_CHAINS; ++c)
        if (s->running[c]) return 1;
    return 0;
}

static int units_running(const cu_state *s) {
    for (int c = 0; c < CU_MAX_CHAINS; ++c)
        if (s->running[c]) return 1;
    return 0;
}

void cu_init(cu_state *s, const cu_config *cfg, const cu_hooks *hooks, uint32_t now_ms) {
    cu_event ev;
    memset(s, 0, sizeof *s);
    if (cfg) {
        s->cfg = *cfg;
    } else {
        cu_default_config(&s->cfg);
    }
    if (s->cfg.chain_count < 1 || s->cfg.chain_count > CU_MAX_CHAINS) s->cfg.chain_count = CU_MAX_CHAINS;
    if (hooks) s->hooks = *hooks;
    /* Units may still run from before a reset (they keep their own power): stop every
     * address on every chain now, and keep the dead-man timer armed as if they ran. */
    s->unknown = 1;
    s->last_write_ms = now_ms;
    cu_stop_all(s);
    memset(&ev, 0, sizeof ev);
    ev.code = CU_EV_BOOT;
    ev.index = 0xFF;
    ev.value = s->cfg.chain_count;
    emit(s, &ev);
}

/* ------------------------------------------------------------------ one write's outcome */

#define NO_INDEX ((size_t)-1)

typedef struct {
    cu_event ev;
    int executed;
    int problems;
} outcome;

static void outcome_init(outcome *o, uint16_t seq) {
    memset(o, 0, sizeof *o);
    o->ev.seq = seq;
    o->ev.index = 0xFF;
}

static void problem(outcome *o, uint8_t reason, size_t index, uint8_t field, long long value, int count) {
    if (!o->problems) {
        o->ev.reason = reason;
        o->ev.index = index == NO_INDEX ? 0xFF : index < 0xFE ? (uint8_t)index : 0xFE;
        o->ev.field = field;
        o->ev.value = value > INT32_MAX ? INT32_MAX : value < INT32_MIN ? INT32_MIN : (int32_t)value;
    }
    o->problems += count;
}

static void refuse(cu_state *s, outcome *o, uint8_t reason, size_t index, uint8_t field, long long value) {
    problem(o, reason, index, field, value, 1);
    s->stats.refused_cmds++;
}

static uint8_t sat8(int v) { return v > 255 ? 255 : (uint8_t)v; }

/* Report the outcome; returns commands executed, or -1 if the write was refused whole
 * (it then does not feed the dead-man timer). */
static int finish(cu_state *s, outcome *o, uint32_t now_ms) {
    int refused = o->problems && !o->executed;
    if (o->problems) {
        o->ev.code = refused ? CU_EV_REFUSED : CU_EV_PARTIAL;
        o->ev.executed = sat8(o->executed);
        o->ev.dropped = sat8(o->problems);
        emit(s, &o->ev);
    }
    if (refused) {
        s->stats.rejected++;
        return -1;
    }
    s->stats.writes++;
    s->last_write_ms = now_ms;
    return o->executed;
}

/* ------------------------------------------------------------------ slots */

/* One slot 00GGGG0M 01AAAAAA 1DDDDFFF, fields by masks as the toolkit firmware takes them. */
static void run_slot(cu_state *s, outcome *o, const uint8_t *d, size_t index) {
    uint8_t chain = (uint8_t)((d[0] >> 2) & 0x0F);
    uint8_t addr = (uint8_t)(d[1] & 0x3F);
    if (chain >= s->cfg.chain_count) {
        refuse(s, o, CU_R_CHAIN, index, CU_F_NONE, chain);
        return;
    }
    if (d[0] & 0x01)
        start_unit(s, chain, addr, d[2]);
    else
        stop_unit(s, chain, addr);
    o->executed++;
}

static int run_slots(cu_state *s, const uint8_t *d, size_t n, uint16_t seq, uint32_t now_ms) {
    outcome o;
    outcome_init(&o, seq);
    if (n % 3) {
        problem(&o, CU_R_LENGTH, NO_INDEX, CU_F_NONE, (long long)n, 1);
        return finish(s, &o, now_ms);
    }
    for (size_t i = 0; i < n; i += 3)
        if (d[i] != 0xFF) run_slot(s, &o, d + i, i / 3);
    return finish(s, &o, now_ms);
}

/* ------------------------------------------------------------------ JSON */

typedef struct {
    const uint8_t *p;
    size_t n, i;
} jreader;

static int is_ws(uint8_t c) { return c == ' ' || c == '\t' || c == '\r' || c == '\n'; }
static int is_digit(uint8_t c) { return c >= '0' && c <= '9'; }
static int is_hex(uint8_t c) { return is_digit(c) || (c >= 'a' && c <= 'f') || (c >= 'A' && c <= 'F'); }

static void skip_ws(jreader *r) {
    while (r->i < r->n && is_ws(r->p[r->i])) r->i++;
}

static int peek(const jreader *r) { return r->i < r->n ? r->p[r->i] : -1; }

/* A JSON string; start and len: its raw bytes between the quotes (escapes not decoded). */
static int read_string(jreader *r, size_t *start, size_t *len) {
    if (peek(r) != '"') return 0;
    r->i++;
    *start = r->i;
    while (r->i < r->n) {
        uint8_t c = r->p[r->i];
        if (c == '"') {
            *len = r->i - *start;
            r->i++;
            return 1;
        }
        if (c < 0x20) return 0;
        if (c == '\\') {
            uint8_t e;
            if (++r->i >= r->n) return 0;
            e = r->p[r->i];
            if (e == 'u') {
                for (int k = 0; k < 4; ++k)
                    if (++r->i >= r->n || !is_hex(r->p[r->i])) return 0;
            } else if (!strchr("\"\\/bfnrt", e) || e == 0) {
                return 0;
            }
        }
        r->i++;
    }
    return 0;
}

/* A JSON number. *is_int: no fraction or exponent; *value: saturated at +-10^15. */
static int read_number(jreader *r, long long *value, int *is_int) {
    int neg = 0;
    long long v = 0;
    *is_int = 1;
    if (peek(r) == '-') {
        neg = 1;
        r->i++;
    }
    if (!is_digit((uint8_t)peek(r))) return 0;
    if (peek(r) == '0') {
        r->i++;
    } else {
        while (is_digit((uint8_t)peek(r))) {
            if (v < 1000000000000000LL) v = v * 10 + (r->p[r->i] - '0');
            r->i++;
        }
    }
    if (peek(r) == '.') {
        *is_int = 0;
        r->i++;
        if (!is_digit((uint8_t)peek(r))) return 0;
        while (is_digit((uint8_t)peek(r))) r->i++;
    }
    if (peek(r) == 'e' || peek(r) == 'E') {
        *is_int = 0;
        r->i++;
        if (peek(r) == '+' || peek(r) == '-') r->i++;
        if (!is_digit((uint8_t)peek(r))) return 0;
        while (is_digit((uint8_t)peek(r))) r->i++;
    }
    *value = neg ? -v : v;
    return 1;
}

static int read_literal(jreader *r, const char *word) {
    size_t k = strlen(word);
    if (r->n - r->i < k || memcmp(r->p + r->i, word, k) != 0) return 0;
    r->i += k;
    return 1;
}

static int skip_value(jreader *r, int depth);

static int skip_container(jreader *r, int depth, uint8_t close, int keyed) {
    size_t a, b;
    if (depth >= CU_JSON_DEPTH) return 0;
    r->i++; /* the opening bracket */
    skip_ws(r);
    if (peek(r) == close) {
        r->i++;
        return 1;
    }
    for (;;) {
        if (keyed) {
            if (!read_string(r, &a, &b)) return 0;
            skip_ws(r);
            if (peek(r) != ':') return 0;
            r->i++;
            skip_ws(r);
        }
        if (!skip_value(r, depth + 1)) return 0;
        skip_ws(r);
        if (peek(r) == ',') {
            r->i++;
            skip_ws(r);
            continue;
        }
        if (peek(r) != close) return 0;
        r->i++;
        return 1;
    }
}

static int skip_value(jreader *r, int depth) {
    size_t a, b;
    long long v;
    int is_int;
    switch (peek(r)) {
    case '"': return read_string(r, &a, &b);
    case '{': return skip_container(r, depth, '}', 1);
    case '[': return skip_container(r, depth, ']', 0);
    case 't': return read_literal(r, "true");
    case 'f': return read_literal(r, "false");
    case 'n': return read_literal(r, "null");
    default: return read_number(r, &v, &is_int);
    }
}

#define CU_N_FIELDS 5
static const char *const kFieldNames[CU_N_FIELDS] = {"addr", "mode", "duty", "freq", "wave"};

typedef struct {
    long long v[CU_N_FIELDS];
    uint8_t have[CU_N_FIELDS];
    uint8_t bad_field; /* a known key whose value is not an integer: its cu_field */
} jcommand;

/* One segment as one object; returns 1, or 0 with *err_at = the offset where it fails. */
static int parse_object(const uint8_t *p, size_t n, jcommand *cmd, size_t *err_at) {
    jreader r;
    r.p = p;
    r.n = n;
    r.i = 0;
    memset(cmd, 0, sizeof *cmd);
    skip_ws(&r);
    if (peek(&r) != '{') goto fail;
    r.i++;
    skip_ws(&r);
    if (peek(&r) == '}') {
        r.i++;
    } else {
        for (;;) {
            size_t ks, kl;
            int f = -1;
            if (!read_string(&r, &ks, &kl)) goto fail;
            for (int k = 0; k < CU_N_FIELDS; ++k)
                if (strlen(kFieldNames[k]) == kl && memcmp(p + ks, kFieldNames[k], kl) == 0) f = k;
            skip_ws(&r);
            if (peek(&r) != ':') goto fail;
            r.i++;
            skip_ws(&r);
            if (f >= 0) {
                long long v;
                int is_int;
                int c = peek(&r);
                if (c == '-' || is_digit((uint8_t)c)) {
                    if (!read_number(&r, &v, &is_int)) goto fail;
                    if (is_int) {
                        cmd->v[f] = v; /* a repeated key: the last one counts, as in ArduinoJson */
                        cmd->have[f] = 1;
                    } else if (!cmd->bad_field) {
                        cmd->bad_field = (uint8_t)(f + 1);
                    }
                } else {
                    if (!skip_value(&r, 1)) goto fail;
                    if (!cmd->bad_field) cmd->bad_field = (uint8_t)(f + 1);
                }
            } else if (!skip_value(&r, 1)) {
                goto fail;
            }
            skip_ws(&r);
            if (peek(&r) == ',') {
                r.i++;
                skip_ws(&r);
                continue;
            }
            if (peek(&r) != '}') goto fail;
            r.i++;
            break;
        }
    }
    skip_ws(&r);
    if (r.i == n) return 1;
fail:
    *err_at = r.i;
    return 0;
}

static int blank(const uint8_t *p, size_t n) {
    for (size_t i = 0; i < n; ++i)
        if (!is_ws(p[i])) return 0;
    return 1;
}

/* One segment: skipped if blank, else one command executed or refused. */
static void run_json_segment(cu_state *s, outcome *o, const uint8_t *p, size_t n, size_t index) {
    static const long long kMax[CU_N_FIELDS] = {CU_JSON_MAX_ID, 1, 15, 3, 1};
    jcommand c;
    size_t err_at = 0;
    uint8_t chain, unit;
    if (blank(p, n)) return;
    if (!parse_object(p, n, &c, &err_at)) {
        refuse(s, o, CU_R_NOT_JSON, index, CU_F_NONE, (long long)err_at);
        return;
    }
    if (c.bad_field) {
        refuse(s, o, CU_R_FIELD, index, c.bad_field, INT32_MIN);
        return;
    }
    /* addr and mode are required; duty, freq and wave default to 0 as the study firmware
     * reads them, and are range-checked on a start only (a stop is never refused for them) */
    for (int f = 0; f < CU_N_FIELDS; ++f) {
        if (f <= 1 && !c.have[f]) {
            refuse(s, o, CU_R_FIELD, index, (uint8_t)(f + 1), INT32_MIN);
            return;
        }
        if ((f <= 1 || c.v[1] == 1) && (c.v[f] < 0 || c.v[f] > kMax[f])) {
            refuse(s, o, CU_R_FIELD, index, (uint8_t)(f + 1), c.v[f]);
            return;
        }
    }
    chain = (uint8_t)(c.v[0] / CU_JSON_PER_CHAIN);
    unit = (uint8_t)(c.v[0] % CU_JSON_PER_CHAIN);
    if (chain >= s->cfg.chain_count) {
        refuse(s, o, CU_R_CHAIN, index, CU_F_ADDR, chain);
        return;
    }
    if (c.v[1] == 1)
        start_unit(s, chain, unit, (uint8_t)((c.v[2] << 3) | (c.v[3] << 1) | c.v[4]));
    else
        stop_unit(s, chain, unit);
    o->executed++;
}

static int run_json(cu_state *s, const uint8_t *d, size_t n, uint16_t seq, uint32_t now_ms) {
    outcome o;
    size_t start = 0, count = 0;
    const uint8_t *nul = (const uint8_t *)memchr(d, 0, n);
    outcome_init(&o, seq);
    if (nul) { /* the study firmware cuts the write at a NUL (String(c_str())); this one refuses it */
        refuse(s, &o, CU_R_NOT_JSON, NO_INDEX, CU_F_NONE, (long long)(nul - d));
        return finish(s, &o, now_ms);
    }
    /* splitJsons as in the study firmware: at most 7 segments, then stop */
    while (start < n && count < CU_JSON_MAX_OBJECTS) {
        const uint8_t *nl = (const uint8_t *)memchr(d + start, '\n', n - start);
        size_t end = nl ? (size_t)(nl - d) : n;
        run_json_segment(s, &o, d + start, end - start, count);
        ++count;
        start = end + 1;
    }
    if (start < n) { /* what the study firmware drops: count its non-blank segments */
        int dropped = 0;
        size_t first = count;
        while (start < n) {
            const uint8_t *nl = (const uint8_t *)memchr(d + start, '\n', n - start);
            size_t end = nl ? (size_t)(nl - d) : n;
            if (!blank(d + start, end - start)) ++dropped;
            start = end + 1;
        }
        if (dropped) {
            problem(&o, CU_R_TOO_MANY, first, CU_F_NONE, dropped, dropped);
            s->stats.dropped_objects += (uint32_t)dropped;
        }
    }
    return finish(s, &o, now_ms);
}

/* ------------------------------------------------------------------ BLE receive queue */

static uint16_t next_seq(cu_state *s) {
    if (++s->rx_seq == 0) s->rx_seq = 1;
    return s->rx_seq;
}

/* Under the lock: a refusal made in the radio task, reported by the next cu_poll. */
static void pend_refusal(cu_state *s, uint16_t seq, uint8_t reason, size_t n) {
    cu_event *last = s->n_pending ? &s->pending[s->n_pending - 1] : NULL;
    s->stats.queue_refused++;
    if (last && reason == CU_R_QUEUE_FULL && last->reason == CU_R_QUEUE_FULL) {
        last->dropped = sat8(last->dropped + 1); /* consecutive refusals: one event, first seq */
        last->value++;
        return;
    }
    if (s->n_pending == CU_PENDING_EVENTS) { /* full: count it in the last one */
        last->dropped = sat8(last->dropped + 1);
        return;
    }
    last = &s->pending[s->n_pending++];
    memset(last, 0, sizeof *last);
    last->code = CU_EV_REFUSED;
    last->reason = reason;
    last->seq = seq;
    last->index = 0xFF;
    last->dropped = 1;
    last->value = reason == CU_R_QUEUE_FULL ? 1 : (n > INT32_MAX ? INT32_MAX : (int32_t)n);
}

uint16_t cu_ble_receive(cu_state *s, const uint8_t *data, size_t n) {
    uint16_t seq;
    lock(s, 1);
    seq = next_seq(s);
    if (n > CU_WRITE_MAX) {
        pend_refusal(s, seq, CU_R_TOO_LONG, n);
        seq = 0;
    } else if (s->q_count == CU_QUEUE_LEN) {
        pend_refusal(s, seq, CU_R_QUEUE_FULL, n);
        seq = 0;
    } else {
        cu_rx *e = &s->queue[s->q_head];
        e->seq = seq;
        e->len = (uint16_t)n;
        if (n) memcpy(e->data, data, n);
        s->q_head = (uint8_t)((s->q_head + 1) % CU_QUEUE_LEN);
        s->q_count++;
    }
    lock(s, 0);
    return seq;
}

static void report_refusals(cu_state *s) {
    cu_event ev[CU_PENDING_EVENTS];
    uint8_t k;
    lock(s, 1);
    k = s->n_pending;
    memcpy(ev, s->pending, sizeof ev);
    s->n_pending = 0;
    lock(s, 0);
    for (uint8_t i = 0; i < k; ++i) {
        s->stats.rejected += ev[i].dropped;
        emit(s, &ev[i]);
    }
}

static int run_write(cu_state *s, const uint8_t *d, size_t n, uint16_t seq, uint32_t now_ms) {
    if (s->cfg.protocol == CU_PROTO_JSON) return run_json(s, d, n, seq, now_ms);
    return run_slots(s, d, n, seq, now_ms);
}

/* Process every queued write (in place: the radio task only fills free entries). */
static int drain(cu_state *s, uint32_t now_ms, uint16_t want_seq) {
    int result = -1;
    for (;;) {
        cu_rx *e;
        int r;
        lock(s, 1);
        if (!s->q_count) {
            lock(s, 0);
            break;
        }
        e = &s->queue[(s->q_head + CU_QUEUE_LEN - s->q_count) % CU_QUEUE_LEN];
        lock(s, 0);
        r = run_write(s, e->data, e->len, e->seq, now_ms);
        if (e->seq == want_seq) result = r;
        lock(s, 1);
        s->q_count--;
        lock(s, 0);
    }
    return result;
}

int cu_ble_write(cu_state *s, const uint8_t *data, size_t n, uint32_t now_ms) {
    uint16_t seq = cu_ble_receive(s, data, n);
    report_refusals(s);
    if (!seq) return -1;
    return drain(s, now_ms, seq);
}

/* ------------------------------------------------------------------ USB serial */

/* Process the buffered serial bytes. Not final (the buffer is full, the batch goes on):
 * keep the bytes that may begin a slot, so alignment holds across the boundary. */
static void serial_chunk(cu_state *s, uint32_t now_ms, int final) {
    const uint8_t *d = s->serial_buf;
    size_t n = s->serial_len, i = 0;
    outcome o;
    outcome_init(&o, 0);
    if (s->cfg.serial_resync) {
        while (i < n) {
            if (i + 3 > n) {
                if (!final) break;
                s->stats.skipped_bytes += (uint32_t)(n - i);
                i = n;
                break;
            }
            if ((d[i] & 0xC2) == 0x00 && (d[i + 1] & 0xC0) == 0x40 && (d[i + 2] & 0x80)) {
                run_slot(s, &o, d + i, i / 3);
                s->serial_took = 1;
                i += 3;
            } else if (d[i] == 0xFF && d[i + 1] == 0xFF && d[i + 2] == 0xFF) {
                s->serial_took = 1; /* a padding slot */
                i += 3;
            } else {
                s->stats.skipped_bytes++;
                i += 1;
            }
        }
    } else {
        size_t whole = n - n % 3;
        if (final && n % 3) { /* strict: a remainder that is not whole slots is refused */
            problem(&o, CU_R_SERIAL, NO_INDEX, CU_F_NONE, (long long)n, 1);
            whole = 0;
            i = n;
        } else {
            for (; i < whole; i += 3)
                if (d[i] != 0xFF) run_slot(s, &o, d + i, i / 3);
            s->serial_took = 1;
        }
    }
    if (o.executed) s->last_write_ms = now_ms;
    if (o.problems) {
        o.ev.code = o.executed ? CU_EV_PARTIAL : CU_EV_REFUSED;
        o.ev.executed = sat8(o.executed);
        o.ev.dropped = sat8(o.problems);
        emit(s, &o.ev);
        if (!o.executed && !s->serial_took) s->stats.rejected++;
    }
    memmove(s->serial_buf, d + i, n - i);
    s->serial_len = n - i;
    if (final) {
        if (s->serial_took) { /* one host write: it feeds the dead-man timer */
            s->stats.writes++;
            s->last_write_ms = now_ms;
        }
        s->serial_took = 0;
    }
}

void cu_serial_input(cu_state *s, const uint8_t *data, size_t n, uint32_t now_ms) {
    if ((s->serial_len || s->serial_took) && (uint32_t)(now_ms - s->last_byte_ms) >= s->cfg.serial_gap_ms)
        serial_chunk(s, s->last_byte_ms, 1);
    for (size_t i = 0; i < n; ++i) {
        if (s->serial_len == CU_SERIAL_BUF) serial_chunk(s, now_ms, 0);
        s->serial_buf[s->serial_len++] = data[i];
    }
    if (n) s->last_byte_ms = now_ms;
}

/* ------------------------------------------------------------------ timer, disconnect */

static void sweep_event(cu_state *s, uint8_t code, int32_t value, int dropped) {
    cu_event ev;
    memset(&ev, 0, sizeof ev);
    ev.code = code;
    ev.index = 0xFF;
    ev.dropped = sat8(dropped);
    ev.value = value;
    emit(s, &ev);
}

void cu_poll(cu_state *s, uint32_t now_ms) {
    report_refusals(s);
    drain(s, now_ms, 0);
    if ((s->serial_len || s->serial_took) && (uint32_t)(now_ms - s->last_byte_ms) >= s->cfg.serial_gap_ms)
        serial_chunk(s, s->last_byte_ms, 1);
    if (s->cfg.watchdog_ms && cu_any_running(s) &&
        (uint32_t)(now_ms - s->last_write_ms) >= s->cfg.watchdog_ms) {
        int boot_only = !units_running(s);
        cu_stop_all(s);
        s->unknown = 0;
        s->stats.watchdog_trips++;
        if (boot_only) s->stats.boot_trips++;
        sweep_event(s, CU_EV_WATCHDOG, boot_only, 0);
    }
}

void cu_disconnect(cu_state *s, uint32_t now_ms) {
    int dropped;
    (void)now_ms;
    report_refusals(s);
    lock(s, 1); /* writes still queued came from a host that is gone: not executed */
    dropped = s->q_count;
    s->q_count = 0;
    lock(s, 0);
    cu_stop_all(s);
    s->unknown = 0;
    s->stats.disconnects++;
    sweep_event(s, CU_EV_DISCONNECT, 0, dropped);
}

void cu_event_pack(const cu_event *ev, uint8_t out[CU_EVENT_SIZE]) {
    uint32_t v = (uint32_t)ev->value;
    out[0] = ev->code;
    out[1] = ev->reason;
    out[2] = (uint8_t)(ev->seq & 0xFF);
    out[3] = (uint8_t)(ev->seq >> 8);
    out[4] = ev->index;
    out[5] = ev->field;
    out[6] = ev->executed;
    out[7] = ev->dropped;
    for (int k = 0; k < 4; ++k) out[8 + k] = (uint8_t)(v >> (8 * k));
}

size_t cu_state_size(void) { return sizeof(cu_state); }

const cu_stats *cu_get_stats(const cu_state *s) { return &s->stats; }
