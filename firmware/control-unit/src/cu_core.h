/* aerohaptix control-unit core: the portable logic of the vest's control unit.
 *
 * Two BLE command formats, one per firmware profile (cu_config.protocol):
 *
 *  - CU_PROTO_JSON: the study's control unit (VibraForge 84488ab,
 *    adafruit_esp32_ble_peripheral.ino, Feather ESP32, FEATHER_ESP32). A write is
 *    split on '\n' exactly as that firmware splits it: at most 7 segments, an
 *    empty segment counts among the 7 and is skipped, everything after the 7th
 *    is dropped. Each segment is one object {"addr","mode","duty","freq","wave"};
 *    addr < 256 is split as chain = addr / 30, unit = addr % 30; mode 1 starts
 *    the unit (address byte (a << 1) | 1, data byte 0x80 | duty << 3 | freq << 1 |
 *    wave), mode 0 stops it (address byte a << 1).
 *  - CU_PROTO_SLOTS: the toolkit's control unit (QTPyS3.ino): 3-byte slots
 *    00GGGG0M 01AAAAAA 1DDDDFFF; a 0xFF slot is skipped; a write whose length is
 *    not a multiple of 3 is refused whole; start = (A << 1) | 1, 0x80 | (b3 & 0x7F).
 *
 * Where the authors' firmware does something unsafe, this core refuses instead
 * and says so through the event callback (the board sends it as a BLE
 * notification): a segment that is not one JSON object (the study firmware
 * reads it as a stop to id 0), a field out of range (it shifts it unmasked into
 * the data byte), a chain without a connector on this board (the toolkit
 * firmware indexes past its 4-entry chain array). Valid commands of the same
 * write still run (a refused start must not take a stop down with it).
 *
 * Added for safety (the authors' firmware has none of it):
 *  - boot sweep: cu_init stops every address (0..63) on every chain of the board,
 *    twice, whatever was commanded before a reset;
 *  - dead-man timer: while any unit may be running (one was last told to start,
 *    or the core has just booted and cannot know), no accepted write for
 *    `watchdog_ms` sweeps every address on every chain again;
 *  - stop every chain when the central disconnects;
 *  - a receive queue (CU_QUEUE_LEN writes): a write that arrives while others
 *    are pending waits its turn; one that cannot be kept is refused with an event;
 *  - USB serial input (slots only) cut into batches at idle gaps; with
 *    `serial_resync`, slots are re-found by their marker bits after stray or
 *    lost bytes; a batch longer than the buffer keeps its slot alignment.
 *
 * Chain bytes leave through the `write` hook, command by command in the order
 * received and chain after chain: the board writes them with EspSoftwareSerial,
 * which bit-bangs and returns when done, so chains never run in parallel.
 *
 * No hardware access, no allocation, plain C99; compiled by the host compiler in
 * the test suite (tests/test_firmware_core.py, also under ASan/UBSan) and by the
 * board toolchain in control-unit.ino.
 */
#ifndef AEROHAPTIX_CU_CORE_H
#define AEROHAPTIX_CU_CORE_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define CU_MAX_CHAINS 16      /* the 4-bit chain field */
#define CU_MAX_ADDRESS 63     /* the 6-bit address field */
#define CU_SERIAL_BUF 1024    /* bytes of USB serial buffered before a batch is processed */
#define CU_STOP_REPEATS 2     /* each stop sweep goes out twice (a unit may drop a byte) */
#define CU_WRITE_MAX 512      /* longest BLE write kept (the GATT attribute limit) */
#define CU_QUEUE_LEN 8        /* BLE writes kept while earlier ones are processed */
#define CU_PENDING_EVENTS 8   /* refusals made in the radio task, reported by cu_poll */
#define CU_JSON_MAX_OBJECTS 7 /* the study firmware's maxJsonCount */
#define CU_JSON_PER_CHAIN 30  /* chain = addr / 30, unit = addr % 30 */
#define CU_JSON_MAX_ID 255    /* the study firmware takes addr < 256 only */
#define CU_JSON_DEPTH 10      /* nesting allowed in an ignored value (ArduinoJson's default) */
#define CU_EVENT_SIZE 12      /* bytes of a packed event (fits a 23-byte-MTU notification) */

enum cu_protocol { CU_PROTO_SLOTS = 0, CU_PROTO_JSON = 1 };

/* Event codes (cu_event.code). */
enum cu_event_code {
    CU_EV_BOOT = 1,       /* the boot sweep went out */
    CU_EV_REFUSED = 2,    /* a write refused: nothing of it executed */
    CU_EV_PARTIAL = 3,    /* a write executed in part (`executed` ran, `dropped` did not) */
    CU_EV_WATCHDOG = 4,   /* the dead-man timer swept every chain */
    CU_EV_DISCONNECT = 5  /* the central went away: every chain swept */
};

/* Why something was refused or dropped (cu_event.reason). */
enum cu_reason {
    CU_R_NONE = 0,
    CU_R_QUEUE_FULL = 1,  /* value: writes refused (CU_QUEUE_LEN were pending) */
    CU_R_TOO_LONG = 2,    /* value: the write's length (> CU_WRITE_MAX) */
    CU_R_LENGTH = 3,      /* slots: value: the length, not a multiple of 3 */
    CU_R_CHAIN = 4,       /* value: a chain without a connector on this board */
    CU_R_NOT_JSON = 5,    /* value: offset in the segment where parsing failed (a NUL: in the write) */
    CU_R_FIELD = 6,       /* `field` missing, not an integer or out of range; value: it */
    CU_R_TOO_MANY = 7,    /* JSON: segments after the 7th dropped (the study rule) */
    CU_R_SERIAL = 8       /* serial strict mode: value: batch length, not a multiple of 3 */
};

/* JSON fields (cu_event.field). */
enum cu_field { CU_F_NONE = 0, CU_F_ADDR = 1, CU_F_MODE = 2, CU_F_DUTY = 3, CU_F_FREQ = 4, CU_F_WAVE = 5 };

typedef struct {
    uint8_t code;      /* enum cu_event_code */
    uint8_t reason;    /* enum cu_reason of the first problem, CU_R_NONE */
    uint16_t seq;      /* the BLE write's number since boot (1 = first); 0: not a BLE write */
    uint8_t index;     /* slot or JSON segment (0-based) of the first problem; 0xFF: none */
    uint8_t field;     /* enum cu_field */
    uint8_t executed;  /* commands of this write executed */
    uint8_t dropped;   /* commands (slots, segments, writes) not executed */
    int32_t value;     /* see enum cu_reason (saturated to int32) */
} cu_event;

typedef void (*cu_write_fn)(void *ctx, uint8_t chain, const uint8_t *bytes, size_t n);
typedef void (*cu_event_fn)(void *ctx, const cu_event *ev);
/* take = 1: enter the critical section shared with the radio task; 0: leave it. */
typedef void (*cu_lock_fn)(void *ctx, int take);

typedef struct {
    cu_write_fn write;  /* chain bytes out (blocking, as EspSoftwareSerial) */
    cu_event_fn event;  /* may be NULL */
    cu_lock_fn lock;    /* may be NULL when one task does everything */
    void *ctx;
} cu_hooks;

typedef struct {
    uint32_t watchdog_ms;   /* 0: no dead-man timer */
    uint32_t serial_gap_ms; /* idle time that ends a USB serial batch */
    uint8_t serial_resync;  /* 1: re-find slots by marker bits; 0: strict (refuse a bad length) */
    uint8_t protocol;       /* enum cu_protocol: what a BLE write carries */
    uint8_t chain_count;    /* chains 0..chain_count-1 have a connector (1..16) */
} cu_config;

typedef struct {
    uint32_t writes;          /* writes (or serial batches) accepted */
    uint32_t rejected;        /* writes (or batches) refused whole */
    uint32_t commands;        /* commands executed */
    uint32_t skipped_bytes;   /* serial bytes skipped while re-synchronising */
    uint32_t watchdog_trips;  /* sweeps by the dead-man timer */
    uint32_t disconnects;     /* sweeps on central disconnect */
    uint32_t refused_cmds;    /* commands (slots, JSON objects) refused one by one */
    uint32_t dropped_objects; /* JSON segments after the 7th, dropped */
    uint32_t queue_refused;   /* BLE writes refused because the queue was full or too long */
    uint32_t boot_trips;      /* dead-man sweeps made only because of the boot's unknown state */
    uint32_t chain_bytes;     /* bytes written to the chains (about 95.5 us each, one chain at a time) */
} cu_stats;

typedef struct {
    uint16_t seq;
    uint16_t len;
    uint8_t data[CU_WRITE_MAX];
} cu_rx;

typedef struct {
    cu_config cfg;
    cu_hooks hooks;
    uint64_t running[CU_MAX_CHAINS]; /* bit a: unit a was last told to start */
    uint8_t unknown;                 /* 1 from boot until a dead-man or disconnect sweep */
    uint32_t last_write_ms;
    /* BLE receive queue: filled by the radio task, drained by cu_poll (under hooks.lock) */
    cu_rx queue[CU_QUEUE_LEN];
    uint8_t q_head, q_count;
    uint16_t rx_seq;
    cu_event pending[CU_PENDING_EVENTS];
    uint8_t n_pending;
    /* USB serial */
    uint8_t serial_buf[CU_SERIAL_BUF];
    size_t serial_len;
    uint32_t last_byte_ms;
    uint8_t serial_took; /* the current batch executed or skipped something (it is a host write) */
    cu_stats stats;
} cu_state;

/* Defaults: JSON on 8 chains (the study's Feather), watchdog 2000 ms, serial gap 2 ms, resync on. */
void cu_default_config(cu_config *cfg);

/* Set up and run the boot sweep at now_ms (the chain UARTs must be ready: it writes).
 * A chain_count outside 1..16 is taken as 16. */
void cu_init(cu_state *s, const cu_config *cfg, const cu_hooks *hooks, uint32_t now_ms);

/* A BLE write arrived (radio task): queued, or refused with an event at the next cu_poll.
 * Returns the write's sequence number, or 0 if refused. */
uint16_t cu_ble_receive(cu_state *s, const uint8_t *data, size_t n);

/* One BLE write processed at once at now_ms (receive + process; one task only).
 * Returns commands executed, or -1 if the write was refused whole. */
int cu_ble_write(cu_state *s, const uint8_t *data, size_t n, uint32_t now_ms);

/* USB serial bytes arriving at now_ms (a batch ends after serial_gap_ms of silence). */
void cu_serial_input(cu_state *s, const uint8_t *data, size_t n, uint32_t now_ms);

/* Call often (every loop iteration): reports refusals, processes queued writes,
 * ends a serial batch, runs the dead-man timer. */
void cu_poll(cu_state *s, uint32_t now_ms);

/* The central disconnected: sweep every chain. */
void cu_disconnect(cu_state *s, uint32_t now_ms);

/* Stop every address (0..63) on every chain of the board, CU_STOP_REPEATS times. */
void cu_stop_all(cu_state *s);

/* 1 if any unit may be running (one was last told to start, or not known since boot). */
int cu_any_running(const cu_state *s);

/* An event as CU_EVENT_SIZE bytes: code, reason, seq (LE16), index, field,
 * executed, dropped, value (LE32): what the board notifies. */
void cu_event_pack(const cu_event *ev, uint8_t out[CU_EVENT_SIZE]);

/* For tests through ctypes: the size of cu_state and a pointer to its stats. */
size_t cu_state_size(void);
const cu_stats *cu_get_stats(const cu_state *s);

#ifdef __cplusplus
}
#endif
#endif
