/*
 * The SMA bench line protocol, version 1 (docs/bench_protocol.md). See protocol.h.
 *
 * sma_lab/plants/protocol_bench.py (BenchProtocol) implements the same state machine in Python; the
 * test suite runs one transcript through both and compares the bytes, so a change here needs the
 * same change there.
 */
#include "protocol.h"

#include <string.h>

/* Constant texts stay in flash on the AVR (2 KB of RAM would otherwise hold a copy of each). */
#if defined(__AVR__)
#include <avr/pgmspace.h>
#define TXT(s) PSTR(s)
#define TXT_BYTE(p) ((char)pgm_read_byte(p))
#else
#define TXT(s) (s)
#define TXT_BYTE(p) (*(p))
#endif

/* ---- reply writer: bounded, always leaves room for "*XX\n" and a NUL ---------------------- */
typedef struct {
    char *buf;
    size_t cap;
    size_t len;
} wr_t;

static void w_char(wr_t *w, char c)
{
    if (w->len + 5 < w->cap) {
        w->buf[w->len++] = c;
    }
}

/* a string in RAM (the configuration's model and firmware names) */
static void w_str(wr_t *w, const char *s)
{
    while (*s) {
        w_char(w, *s++);
    }
}

/* a constant text, TXT("...") */
static void w_text(wr_t *w, const char *t)
{
    char c;
    while ((c = TXT_BYTE(t)) != '\0') {
        w_char(w, c);
        t++;
    }
}

static char hex_digit(unsigned v)
{
    return (char)(v < 10u ? '0' + v : 'A' + (v - 10u));
}

static void w_u32(wr_t *w, uint32_t v)
{
    char t[10];
    int i = 0;
    do {
        t[i++] = (char)('0' + v % 10u);
        v /= 10u;
    } while (v);
    while (i) {
        w_char(w, t[--i]);
    }
}

static void w_hex2(wr_t *w, uint8_t v)
{
    w_char(w, hex_digit(v >> 4));
    w_char(w, hex_digit(v & 15u));
}

/* v / 10^decimals with exactly `decimals` fraction digits (1..3); SMA_INVALID as "nan" */
static void w_fixed(wr_t *w, int32_t v, int decimals)
{
    uint32_t a, scale = 1, frac;
    int k;
    if (v == SMA_INVALID) {
        w_text(w, TXT("nan"));
        return;
    }
    if (v < 0) {
        w_char(w, '-');
        a = (uint32_t)(-(int64_t)v);
    } else {
        a = (uint32_t)v;
    }
    for (k = 0; k < decimals; k++) {
        scale *= 10u;
    }
    w_u32(w, a / scale);
    w_char(w, '.');
    frac = a % scale;
    for (k = decimals - 1; k >= 0; k--) {
        uint32_t p = 1;
        int j;
        for (j = 0; j < k; j++) {
            p *= 10u;
        }
        w_char(w, (char)('0' + (frac / p) % 10u));
    }
}

static void w_seq(wr_t *w, int32_t seq)
{
    if (seq < 0) {
        w_char(w, '-');
    } else {
        w_u32(w, (uint32_t)seq);
    }
}

static void w_begin(wr_t *w, char *out, size_t cap)
{
    w->buf = out;
    w->cap = cap < SMA_REPLY_MAX ? cap : SMA_REPLY_MAX;
    w->len = 0;
}

static size_t w_finish(wr_t *w)
{
    uint8_t crc;
    if (w->cap < 5) {
        return 0;
    }
    crc = sma_crc8((const uint8_t *)w->buf, w->len);
    w->buf[w->len++] = '*';
    w->buf[w->len++] = hex_digit(crc >> 4u);
    w->buf[w->len++] = hex_digit(crc & 15u);
    w->buf[w->len++] = '\n';
    w->buf[w->len] = '\0';
    return w->len;
}

/* ---- checksums and numbers --------------------------------------------------------------- */
uint8_t sma_crc8(const uint8_t *data, size_t n)
{
    uint8_t crc = 0;
    size_t i;
    int bit;
    for (i = 0; i < n; i++) {
        crc ^= data[i];
        for (bit = 0; bit < 8; bit++) {
            unsigned shifted = (unsigned)crc << 1;
            crc = (uint8_t)((crc & 0x80u) ? (shifted ^ 0x07u) : shifted);
        }
    }
    return crc;
}

static int is_digit(uint8_t c)
{
    return c >= '0' && c <= '9';
}

static int hex_value(uint8_t c)
{
    if (c >= '0' && c <= '9') {
        return c - '0';
    }
    if (c >= 'A' && c <= 'F') {
        return c - 'A' + 10;
    }
    return -1; /* upper case only: a bit flip between 'A' and 'a' must not go unnoticed */
}

int sma_parse_fixed(const char *s, size_t n, int decimals, int32_t *out)
{
    size_t i = 0, start;
    int neg = 0, nfrac = 0;
    int32_t v = 0;
    if (i < n && s[i] == '-') {
        neg = 1;
        i++;
    }
    start = i;
    while (i < n && is_digit((uint8_t)s[i])) {
        v = v * 10 + (s[i] - '0');
        i++;
        if (i - start > 6) {
            return 0;
        }
    }
    if (i == start) {
        return 0;
    }
    if (i < n && s[i] == '.') {
        i++;
        while (i < n && is_digit((uint8_t)s[i])) {
            if (++nfrac > decimals) {
                return 0;
            }
            v = v * 10 + (s[i] - '0');
            i++;
        }
        if (nfrac == 0) {
            return 0;
        }
    }
    if (i != n) {
        return 0;
    }
    for (; nfrac < decimals; nfrac++) {
        v *= 10;
    }
    *out = neg ? -v : v;
    return 1;
}

/* "0" or 1..65535 without leading zeros */
static int parse_seq(const uint8_t *s, size_t n, int32_t *seq)
{
    size_t i;
    int32_t v = 0;
    if (n < 1 || n > 5 || (n > 1 && s[0] == '0')) {
        return 0;
    }
    for (i = 0; i < n; i++) {
        if (!is_digit(s[i])) {
            return 0;
        }
        v = v * 10 + (s[i] - '0');
    }
    if (v > 65535) {
        return 0;
    }
    *seq = v;
    return 1;
}

/* ---- the state machine ------------------------------------------------------------------- */
static uint32_t now_ms(sma_bench_t *b)
{
    return b->hw->now_ms(b->hw->ctx);
}

static void current_off(sma_bench_t *b)
{
    b->setpoint_mA = 0;
    b->hw->set_current(b->hw->ctx, 0);
}

uint8_t sma_flags(const sma_bench_t *b)
{
    return (uint8_t)(b->latched | b->faults);
}

void sma_init(sma_bench_t *b, const sma_config_t *cfg, const sma_hw_t *hw)
{
    memset(b, 0, sizeof *b);
    b->cfg = cfg;
    b->hw = hw;
    b->last_T_cC = SMA_INVALID;
    current_off(b);
    b->t0_ms = now_ms(b);
    b->last_valid_ms = b->t0_ms;
}

static void tick_at(sma_bench_t *b, uint32_t now)
{
    if (b->setpoint_mA > 0 && (uint32_t)(now - b->last_valid_ms) > b->cfg->wdt_ms) {
        b->latched |= SMA_FLAG_WATCHDOG;
        current_off(b);
    }
}

void sma_tick(sma_bench_t *b)
{
    tick_at(b, now_ms(b));
}

void sma_emergency_off(sma_bench_t *b)
{
    b->latched |= SMA_FLAG_ESTOP;
    current_off(b);
}

void sma_monitor(sma_bench_t *b, const sma_sensors_t *s)
{
    uint8_t f = 0;
    if (s->T_cC == SMA_INVALID) {
        f |= SMA_FLAG_TC_FAULT;
    }
    if (s->len_um == SMA_INVALID) {
        f |= SMA_FLAG_LEN_FAULT;
    }
    if (s->I_mA == SMA_INVALID) {
        f |= SMA_FLAG_I_FAULT;
    }
    b->faults = f;
    if (s->T_cC != SMA_INVALID) {
        b->last_T_cC = s->T_cC;
        if (s->T_cC > b->cfg->tmax_cC && !(b->latched & SMA_FLAG_OVERTEMP)) {
            b->latched |= SMA_FLAG_OVERTEMP;
            current_off(b);
        }
    }
    if ((f & SMA_BLOCKING_FAULTS) && b->setpoint_mA > 0) {
        current_off(b);
    }
}

size_t sma_hello(sma_bench_t *b, char *out, size_t cap)
{
    wr_t w;
    w_begin(&w, out, cap);
    w_text(&w, TXT("HELLO - model="));
    w_str(&w, b->cfg->model);
    w_text(&w, TXT(" fw="));
    w_str(&w, b->cfg->fw);
    w_text(&w, TXT(" proto="));
    w_u32(&w, SMA_PROTOCOL_VERSION);
    return w_finish(&w);
}

/* "ERR <seq|-> <code> <NAME> " (name a TXT) then the caller writes its text and calls w_finish */
static void err_head(wr_t *w, int32_t seq, int code, const char *name)
{
    w_text(w, TXT("ERR "));
    w_seq(w, seq);
    w_char(w, ' ');
    w_u32(w, (uint32_t)code);
    w_char(w, ' ');
    w_text(w, name);
    w_char(w, ' ');
}

static size_t reply_err(char *out, size_t cap, int32_t seq, int code, const char *name, const char *text)
{
    wr_t w;
    w_begin(&w, out, cap);
    err_head(&w, seq, code, name);
    w_text(&w, text);
    return w_finish(&w);
}

static size_t reply_off(char *out, size_t cap, int32_t seq)
{
    wr_t w;
    w_begin(&w, out, cap);
    w_text(&w, TXT("OK "));
    w_seq(&w, seq);
    w_text(&w, TXT(" OFF"));
    return w_finish(&w);
}

enum { CMD_NONE, CMD_ID, CMD_SET, CMD_READ, CMD_STAT, CMD_RST, CMD_OFF };

/* token t[0..n) equals the constant text `name` */
static int token_is(const uint8_t *t, size_t n, const char *name)
{
    size_t i;
    for (i = 0; i < n; i++) {
        char c = TXT_BYTE(name + i);
        if (c == '\0' || c != (char)t[i]) {
            return 0; /* the name ended first, or differs */
        }
    }
    return TXT_BYTE(name + n) == '\0';
}

static int lookup(const uint8_t *t, size_t n)
{
    if (token_is(t, n, TXT("ID?"))) return CMD_ID;
    if (token_is(t, n, TXT("SET"))) return CMD_SET;
    if (token_is(t, n, TXT("READ"))) return CMD_READ;
    if (token_is(t, n, TXT("STAT"))) return CMD_STAT;
    if (token_is(t, n, TXT("RST"))) return CMD_RST;
    if (token_is(t, n, TXT("OFF"))) return CMD_OFF;
    return CMD_NONE;
}

static size_t execute(sma_bench_t *b, int cmd, int32_t seq, int32_t value_mA, uint32_t now, char *out,
                      size_t cap)
{
    const sma_config_t *c = b->cfg;
    wr_t w;
    w_begin(&w, out, cap);
    switch (cmd) {
    case CMD_ID:
        w_text(&w, TXT("ID "));
        w_seq(&w, seq);
        w_text(&w, TXT(" model="));
        w_str(&w, c->model);
        w_text(&w, TXT(" fw="));
        w_str(&w, c->fw);
        w_text(&w, TXT(" proto="));
        w_u32(&w, SMA_PROTOCOL_VERSION);
        w_text(&w, TXT(" imax_A="));
        w_fixed(&w, c->imax_mA, 3);
        w_text(&w, TXT(" tmax_degC="));
        w_fixed(&w, c->tmax_cC, 2);
        w_text(&w, TXT(" wdt_ms="));
        w_u32(&w, c->wdt_ms);
        w_text(&w, TXT(" tmin_ms="));
        w_u32(&w, c->tmin_ms);
        w_text(&w, TXT(" tres_degC="));
        w_fixed(&w, c->tres_cC, 2);
        w_text(&w, TXT(" lres_mm="));
        w_fixed(&w, c->lres_um, 3);
        w_text(&w, TXT(" ires_A="));
        w_fixed(&w, c->ires_mA, 3);
        break;
    case CMD_SET:
        if (value_mA < 0) {
            err_head(&w, seq, SMA_ERR_RANGE, TXT("RANGE"));
            w_text(&w, TXT("current below 0 A"));
        } else if (value_mA > c->imax_mA) {
            err_head(&w, seq, SMA_ERR_RANGE, TXT("RANGE"));
            w_text(&w, TXT("current "));
            w_fixed(&w, value_mA, 3);
            w_text(&w, TXT(" A above I_max "));
            w_fixed(&w, c->imax_mA, 3);
            w_text(&w, TXT(" A"));
        } else if (value_mA > 0 && b->latched) {
            err_head(&w, seq, SMA_ERR_LATCHED, TXT("LATCHED"));
            w_text(&w, TXT("flags "));
            w_hex2(&w, sma_flags(b));
            w_text(&w, TXT("; send RST"));
        } else if (value_mA > 0 && (b->faults & SMA_BLOCKING_FAULTS)) {
            err_head(&w, seq, SMA_ERR_FAULT, TXT("FAULT"));
            w_text(&w, TXT("flags "));
            w_hex2(&w, sma_flags(b));
            w_text(&w, TXT("; current stays off"));
        } else {
            b->setpoint_mA = value_mA;
            b->hw->set_current(b->hw->ctx, value_mA);
            w_text(&w, TXT("OK "));
            w_seq(&w, seq);
            w_text(&w, TXT(" SET "));
            w_fixed(&w, value_mA, 3);
        }
        break;
    case CMD_READ: {
        sma_sensors_t s;
        uint32_t t;
        s.T_cC = s.len_um = s.I_mA = SMA_INVALID;
        b->hw->read_sensors(b->hw->ctx, b->n, &s);
        sma_monitor(b, &s);
        t = now_ms(b) - b->t0_ms;
        w_text(&w, TXT("S "));
        w_seq(&w, seq);
        w_char(&w, ' ');
        w_u32(&w, b->n);
        w_char(&w, ' ');
        w_u32(&w, t);
        w_char(&w, ' ');
        w_fixed(&w, s.T_cC, 2);
        w_char(&w, ' ');
        w_fixed(&w, s.len_um, 3);
        w_char(&w, ' ');
        w_fixed(&w, s.I_mA, 3);
        w_char(&w, ' ');
        w_hex2(&w, sma_flags(b));
        b->n++;
        break;
    }
    case CMD_STAT:
        w_text(&w, TXT("ST "));
        w_seq(&w, seq);
        w_char(&w, ' ');
        w_u32(&w, now - b->t0_ms);
        w_char(&w, ' ');
        w_fixed(&w, b->setpoint_mA, 3);
        w_char(&w, ' ');
        w_hex2(&w, sma_flags(b));
        break;
    case CMD_RST:
        current_off(b);
        b->latched &= (uint8_t)~(SMA_FLAG_WATCHDOG | SMA_FLAG_ESTOP);
        if (!(b->last_T_cC != SMA_INVALID && b->last_T_cC > c->tmax_cC)) {
            b->latched &= (uint8_t)~SMA_FLAG_OVERTEMP;
        }
        b->n = 0;
        if (b->hw->on_reset) {
            b->hw->on_reset(b->hw->ctx);
        }
        b->t0_ms = now_ms(b);
        b->last_valid_ms = b->t0_ms;
        w_text(&w, TXT("OK "));
        w_seq(&w, seq);
        w_text(&w, TXT(" RST"));
        break;
    default:
        break;
    }
    return w_finish(&w);
}

static size_t handle_line(sma_bench_t *b, const uint8_t *line, size_t len, int overflow, char *out,
                          size_t cap)
{
    uint32_t now = now_ms(b);
    const uint8_t *star;
    size_t blen, i, ntok = 0, expect;
    size_t tok_start[4], tok_len[4];
    int is_off, cmd, given;
    int32_t seq = -1, value_mA = 0;
    uint8_t crc;
    size_t n;

    tick_at(b, now);
    if (len == 0 && !overflow) {
        return 0;
    }

    /* OFF is obeyed in any form: checksum, sequence rules and replay memory do not apply */
    for (i = 0; i < len && line[i] != ' ' && line[i] != '*'; i++) {
    }
    is_off = token_is(line, i, TXT("OFF"));
    if (is_off) {
        sma_emergency_off(b);
    }
#define FAIL(seq_, code_, name_, text_) \
    return is_off ? reply_off(out, cap, -1) : reply_err(out, cap, (seq_), (code_), TXT(name_), TXT(text_))

    if (overflow) {
        FAIL(-1, SMA_ERR_TOOLONG, "TOOLONG", "line longer than 64 characters");
    }
    star = (const uint8_t *)memchr(line, '*', len);
    if (!star) {
        FAIL(-1, SMA_ERR_CHECKSUM, "CHECKSUM", "missing checksum");
    }
    blen = (size_t)(star - line);
    if (len - blen != 3 || hex_value(star[1]) < 0 || hex_value(star[2]) < 0) {
        FAIL(-1, SMA_ERR_CHECKSUM, "CHECKSUM", "bad checksum field");
    }
    crc = sma_crc8(line, blen);
    given = hex_value(star[1]) * 16 + hex_value(star[2]);
    if (crc != given) {
        wr_t w;
        if (is_off) {
            return reply_off(out, cap, -1);
        }
        w_begin(&w, out, cap);
        err_head(&w, -1, SMA_ERR_CHECKSUM, TXT("CHECKSUM"));
        w_text(&w, TXT("expected "));
        w_hex2(&w, crc);
        return w_finish(&w);
    }
    for (i = 0; i < blen; i++) {
        if (line[i] < 0x20 || line[i] > 0x7E) {
            FAIL(-1, SMA_ERR_SYNTAX, "SYNTAX", "bad character");
        }
    }
    if (blen == 0 || line[0] == ' ' || line[blen - 1] == ' ') {
        FAIL(-1, SMA_ERR_SYNTAX, "SYNTAX", "bad spacing");
    }
    for (i = 0; i + 1 < blen; i++) {
        if (line[i] == ' ' && line[i + 1] == ' ') {
            FAIL(-1, SMA_ERR_SYNTAX, "SYNTAX", "bad spacing");
        }
    }
    /* tokens (a fifth or later token only counts) */
    i = 0;
    while (i < blen) {
        size_t s = i;
        while (i < blen && line[i] != ' ') {
            i++;
        }
        if (ntok < 4) {
            tok_start[ntok] = s;
            tok_len[ntok] = i - s;
        }
        ntok++;
        i++; /* the single space */
    }
    if (ntok < 2 || !parse_seq(line + tok_start[1], tok_len[1], &seq)) {
        FAIL(-1, SMA_ERR_SYNTAX, "SYNTAX", "bad sequence number");
    }
    cmd = lookup(line + tok_start[0], tok_len[0]);
    if (cmd == CMD_OFF) {
        return reply_off(out, cap, ntok == 2 ? seq : -1);
    }
    if (cmd == CMD_NONE) {
        FAIL(seq, SMA_ERR_UNKNOWN, "UNKNOWN", "unknown command");
    }
    expect = cmd == CMD_SET ? 3 : 2;
    if (ntok != expect) {
        FAIL(seq, SMA_ERR_SYNTAX, "SYNTAX", "wrong number of arguments");
    }
    if (cmd == CMD_SET && !sma_parse_fixed((const char *)line + tok_start[2], tok_len[2], 3, &value_mA)) {
        FAIL(seq, SMA_ERR_SYNTAX, "SYNTAX", "bad number");
    }
#undef FAIL

    /* the replay memory: the same request again gets the same reply, and is not executed again */
    if (b->last_req_len && b->last_seq == (uint16_t)seq) {
        if (b->last_req_len == blen && memcmp(b->last_req, line, blen) == 0) {
            b->last_valid_ms = now;
            n = b->last_reply_len;
            if (n + 1 > cap) {
                return 0;
            }
            memcpy(out, b->last_reply, n + 1);
            return n;
        }
        return reply_err(out, cap, seq, SMA_ERR_SEQ, TXT("SEQ"),
                         TXT("sequence number reused by a different request"));
    }
    b->last_valid_ms = now;
    n = execute(b, cmd, seq, value_mA, now, out, cap);
    if (n > 0) {
        memcpy(b->last_req, line, blen);
        b->last_req_len = (uint8_t)blen;
        b->last_seq = (uint16_t)seq;
        memcpy(b->last_reply, out, n + 1);
        b->last_reply_len = (uint8_t)n;
    }
    return n;
}

size_t sma_feed(sma_bench_t *b, uint8_t byte, char *out, size_t cap)
{
    size_t n, len;
    int overflow;
    if (byte == '\n') {
        len = b->line_len;
        overflow = b->overflow;
        if (!overflow && len > 0 && b->line[len - 1] == '\r') {
            len--;
        }
        if (len > SMA_MAX_LINE) {
            overflow = 1;
            len = SMA_MAX_LINE;
        }
        n = handle_line(b, b->line, len, overflow, out, cap);
        b->line_len = 0;
        b->overflow = 0;
        return n;
    }
    if (b->line_len < SMA_MAX_LINE + 1) {
        b->line[b->line_len++] = byte;
    } else {
        b->overflow = 1;
    }
    return 0;
}
