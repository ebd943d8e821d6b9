/*
 * ftq_guard.c: what both loaders (ftq_loader.c, FMI 2.0; ftq_loader3.c, FMI 3.0) check before a
 * host's call reaches the exporter's binary (declared in ftq_guard.h):
 *
 * - resource locations: every form FMI allows (ftq_uri_folder), percent-decoded to bytes and
 *   used as bytes, and the folder handed to the exporter in a form its binary can take
 *   (ftq_exporter_folder: pythonfmu's constructor crashes on what it cannot parse);
 * - the FMU's interface (resources/ftq_interface.txt, written by the build with the model
 *   description): its GUID or instantiation token and each variable's value reference, type,
 *   causality, variability and number of values, so that a value reference is checked before it
 *   is used (ftq_check_refs);
 * - live instances and FMU states, each a registry of pointers (ftq_registry): a pointer the FMU
 *   did not hand out, or one already freed, is refused before it is dereferenced;
 * - FMU state bytes: the frame of docs/FMU_STATE.md (magic, version, GUID, length, CRC-32) is
 *   checked here (ftq_check_state) before the bytes reach Python, which parses them as data;
 * - one lock for the whole process (ftq_process_lock), whichever FMU asks first: the interpreter
 *   starts once, and two FMUs instantiated at once on two threads take turns.
 */
#define _GNU_SOURCE

#include <dlfcn.h>
#include <errno.h>
#include <fcntl.h>
#include <math.h>
#include <pthread.h>
#include <stdatomic.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>
#include <sys/stat.h>
#include <unistd.h>

#include "ftq_guard.h"

/* -- resource locations ------------------------------------------------------------------------- */

static int ftq_hex(int c)
{
    if (c >= '0' && c <= '9')
        return c - '0';
    if (c >= 'a' && c <= 'f')
        return c - 'a' + 10;
    if (c >= 'A' && c <= 'F')
        return c - 'A' + 10;
    return -1;
}

/* The folder a file URI names, as bytes in path[]: file:///abs, file:/abs and file://localhost/abs,
   with or without a trailing slash, %XX decoded to bytes (a '%' not followed by two hex digits, and
   a raw '#' or '?', are taken literally: hosts that join "file://" and a path pass them so).  1 if
   it names a folder; else 0 with why[] saying what is wrong. */
int ftq_uri_folder(const char *uri, char *path, size_t size, char *why, size_t wsize)
{
    if (!uri) {
        snprintf(why, wsize, "the resource location is NULL");
        return 0;
    }
    if (strncasecmp(uri, "file:", 5) != 0) {
        snprintf(why, wsize, "the resource location \"%s\" is not a file URI (file:///...)", uri);
        return 0;
    }
    const char *p = uri + 5;
    if (p[0] == '/' && p[1] == '/') { /* an authority: empty or localhost, this machine */
        const char *host = p + 2, *slash = strchr(host, '/');
        size_t n = slash ? (size_t)(slash - host) : strlen(host);
        if (!(n == 0 || (n == 9 && strncasecmp(host, "localhost", 9) == 0))) {
            snprintf(why, wsize, "the resource location \"%s\" names the host \"%.*s\", not this machine", uri,
                     (int)n, host);
            return 0;
        }
        p = host + n;
    }
    if (*p != '/') {
        snprintf(why, wsize, "the resource location \"%s\" names no absolute path", uri);
        return 0;
    }
    size_t k = 0;
    for (; *p; ++p) {
        int c = (unsigned char)*p;
        if (c == '%' && ftq_hex(p[1]) >= 0 && ftq_hex(p[2]) >= 0) {
            c = ftq_hex(p[1]) * 16 + ftq_hex(p[2]);
            p += 2;
            if (c == 0) {
                snprintf(why, wsize, "the resource location \"%s\" holds %%00", uri);
                return 0;
            }
        }
        if (k + 1 >= size) {
            snprintf(why, wsize, "the resource location \"%.200s...\" is too long", uri);
            return 0;
        }
        path[k++] = (char)c;
    }
    path[k] = 0;
    return 1;
}

/* path[] without trailing slashes; 1 if it is a folder, else 0 with why[]. */
int ftq_is_folder(char *path, const char *given, char *why, size_t wsize)
{
    size_t n = strlen(path);
    while (n > 1 && path[n - 1] == '/')
        path[--n] = 0;
    struct stat st;
    if (stat(path, &st) != 0) {
        snprintf(why, wsize, "the resource location \"%s\" names no folder: %s: %s", given, path, strerror(errno));
        return 0;
    }
    if (!S_ISDIR(st.st_mode)) {
        snprintf(why, wsize, "the resource location \"%s\" names %s, which is not a folder", given, path);
        return 0;
    }
    return 1;
}

/* Whether the exporter's binary can take ``path`` as it is: printable ASCII, and nothing it rewrites
   (pythonfmu replaces "%20" by a space and cuts "file://" out wherever they are). */
static int ftq_plain_path(const char *path)
{
    for (const unsigned char *c = (const unsigned char *)path; *c; ++c)
        if (*c < 0x20 || *c > 0x7e)
            return 0;
    return !strstr(path, "%20") && !strstr(path, "file://");
}

/* The folder in a form the exporter's binary takes, into out[]: ``path`` itself where it is plain
   (ftq_plain_path), else /proc/self/fd/<n> of the folder opened here (*fd, closed with the
   instance): the bytes of the path never pass through a decoder that may fail or guess. */
int ftq_exporter_folder(const char *path, char *out, size_t size, int *fd, char *why, size_t wsize)
{
    *fd = -1;
    if (ftq_plain_path(path)) {
        snprintf(out, size, "%s", path);
        return 1;
    }
    *fd = open(path, O_RDONLY | O_DIRECTORY | O_CLOEXEC);
    if (*fd < 0) {
        snprintf(why, wsize, "cannot open the resource folder %s: %s", path, strerror(errno));
        return 0;
    }
    snprintf(out, size, "/proc/self/fd/%d", *fd);
    struct stat st;
    if (stat(out, &st) != 0 || !S_ISDIR(st.st_mode)) { /* no /proc: the path as it is, the best left */
        close(*fd);
        *fd = -1;
        snprintf(out, size, "%s", path);
    }
    return 1;
}

/* -- the FMU's interface ------------------------------------------------------------------------ */

#define FTQ_INTERFACE_FILE "ftq_interface.txt"



void ftq_interface_free(struct ftq_interface *in)
{
    free(in->vars);
    free(in->index);
    in->vars = NULL;
    in->index = NULL;
    in->n = 0;
}

static char ftq_code(const char *word, const char *const words[], const char *codes)
{
    for (int i = 0; words[i]; ++i)
        if (strcmp(word, words[i]) == 0)
            return codes[i];
    return 0;
}

/* Read <folder>/ftq_interface.txt (see the header); 1, or 0 with why[]. */
int ftq_read_interface(const char *folder, struct ftq_interface *in, char *why, size_t wsize)
{
    static const char *const types[] = {"Real", "Float64", "Integer", "Int32", "Boolean", "String", NULL};
    static const char *const causalities[] = {"parameter", "calculatedParameter", "structuralParameter", "input",
                                              "output", "local", "independent", NULL};
    static const char *const variabilities[] = {"constant", "fixed", "tunable", "discrete", "continuous", NULL};
    memset(in, 0, sizeof *in);
    char file[4200];
    snprintf(file, sizeof file, "%s/" FTQ_INTERFACE_FILE, folder);
    FILE *f = fopen(file, "r");
    if (!f) {
        snprintf(why, wsize, "cannot read %s: %s (the FMU's resources are incomplete)", file, strerror(errno));
        return 0;
    }
    char line[1024];
    int ok = fgets(line, sizeof line, f) && strncmp(line, "ftq-fmu interface 1", 19) == 0;
    size_t cap = 0;
    while (ok && fgets(line, sizeof line, f)) {
        line[strcspn(line, "\r\n")] = 0;
        if (strncmp(line, "guid ", 5) == 0) {
            snprintf(in->guid, sizeof in->guid, "%s", line + 5);
            continue;
        }
        unsigned vr, count;
        char type[32], causality[32], variability[32];
        if (sscanf(line, "var %u %31s %31s %31s %u", &vr, type, causality, variability, &count) != 5) {
            ok = 0;
            break;
        }
        if (in->n == cap) {
            cap = cap ? 2 * cap : 64;
            struct ftq_var *grown = (struct ftq_var *)realloc(in->vars, cap * sizeof *grown);
            if (!grown) {
                ok = 0;
                break;
            }
            in->vars = grown;
        }
        struct ftq_var v = {vr, ftq_code(type, types, "FFIIBS"), ftq_code(causality, causalities, "pcsiolx"),
                            ftq_code(variability, variabilities, "kftdc"), count};
        if (!v.type || !v.causality || !v.variability || vr > 1000000) {
            ok = 0;
            break;
        }
        in->vars[in->n++] = v;
        if (vr > in->max_vr)
            in->max_vr = vr;
    }
    fclose(f);
    if (ok && in->n) {
        in->index = (int *)malloc((in->max_vr + 1) * sizeof(int));
        ok = in->index != NULL;
        for (unsigned i = 0; ok && i <= in->max_vr; ++i)
            in->index[i] = -1;
        for (size_t i = 0; ok && i < in->n; ++i)
            in->index[in->vars[i].vr] = (int)i;
    }
    if (!ok) {
        ftq_interface_free(in);
        snprintf(why, wsize, "%s is not an ftq-fmu interface file (line \"%.100s\")", file, line);
    }
    return ok;
}

static const struct ftq_var *ftq_var_of(const struct ftq_interface *in, unsigned vr)
{
    if (!in->index || vr > in->max_vr || in->index[vr] < 0)
        return NULL;
    return &in->vars[in->index[vr]];
}

/* the FMI name of a type code, for messages */
static const char *ftq_type_name(char type, int fmi3)
{
    switch (type) {
    case 'F':
        return fmi3 ? "Float64" : "Real";
    case 'I':
        return fmi3 ? "Int32" : "Integer";
    case 'B':
        return "Boolean";
    case 'S':
        return "String";
    default:
        return "another type";
    }
}

/* Whether ``n`` value references vr[] (FMI 3.0, ``fmi3``: with ``values`` values in all; FMI 2.0:
   one value each, ``values`` unused) are all of ``type`` and, with ``setting``, may be set in this
   phase (``configured``: after initialisation, when fixed parameters no longer change).  1, or 0
   with why[] naming the first wrong reference and the call. */
static int ftq_check_refs(const struct ftq_interface *in, const char *call, const unsigned vr[], size_t n,
                          size_t values, const void *array, char type, int setting, int configured, int fmi3,
                          char *why, size_t wsize)
{
    if (n && !vr) {
        snprintf(why, wsize, "%s: valueReferences is NULL for %zu value references", call, n);
        return 0;
    }
    size_t total = 0;
    for (size_t i = 0; i < n; ++i) {
        const struct ftq_var *v = ftq_var_of(in, vr[i]);
        if (!v) {
            snprintf(why, wsize, "%s: value reference %u (valueReferences[%zu]) is not a variable of this FMU", call,
                     vr[i], i);
            return 0;
        }
        if (v->type != type) {
            snprintf(why, wsize, "%s: value reference %u (valueReferences[%zu]) is a %s variable, not %s", call,
                     vr[i], i, ftq_type_name(v->type, fmi3), ftq_type_name(type, fmi3));
            return 0;
        }
        if (setting) {
            int fixed = v->variability == 'f' || v->variability == 'k';
            const char *no = NULL;
            if (v->causality == 'o' || v->causality == 'c' || v->causality == 'l')
                no = "is computed by the FMU (an output or local variable) and cannot be set";
            else if (v->causality == 'x')
                no = "is the independent variable and cannot be set";
            else if (v->variability == 'k')
                no = "is a constant";
            else if (fixed && configured)
                no = "is a fixed parameter: it can be set only before initialisation ends";
            if (no) {
                snprintf(why, wsize, "%s: value reference %u (valueReferences[%zu]) %s", call, vr[i], i, no);
                return 0;
            }
        }
        total += v->count;
    }
    if (fmi3 && values != total) {
        snprintf(why, wsize, "%s: nValues is %zu, the %zu value references have %zu values", call, values, n, total);
        return 0;
    }
    if ((fmi3 ? values : n) && !array) {
        snprintf(why, wsize, "%s: the values array is NULL", call);
        return 0;
    }
    return 1;
}


static int ftq_same_refs(const struct ftq_checked *k, const unsigned vr[], size_t n, size_t values, int configured)
{
    return k->vr && k->n == n && k->values == values && k->configured == configured &&
           memcmp(k->vr, vr, n * sizeof *vr) == 0;
}

static void ftq_remember_refs(struct ftq_checked *k, const unsigned vr[], size_t n, size_t values, int configured)
{
    if (n > k->capacity) {
        unsigned *grown = (unsigned *)realloc(k->vr, n * sizeof *grown);
        if (!grown)
            return;
        k->vr = grown;
        k->capacity = n;
    }
    if (!k->vr)
        return;
    memcpy(k->vr, vr, n * sizeof *vr);
    k->n = n;
    k->values = values;
    k->configured = configured;
}

/* ftq_check_refs, skipped where ``k`` holds the same list: 1 if the call may go on. */
int ftq_check_refs_once(struct ftq_checked *k, const struct ftq_interface *in, const char *call,
                        const unsigned vr[], size_t n, size_t values, const void *array, char type, int setting,
                        int configured, int fmi3, char *why, size_t wsize)
{
    if (n && vr && array && ftq_same_refs(k, vr, n, values, configured))
        return 1;
    if (!ftq_check_refs(in, call, vr, n, values, array, type, setting, configured, fmi3, why, wsize))
        return 0;
    if (n)
        ftq_remember_refs(k, vr, n, values, configured);
    return 1;
}

/* Whether s is well-formed UTF-8 (no overlong forms, no surrogates, nothing above U+10FFFF): what
   the slave's Python can take as a string. */
int ftq_utf8(const char *s)
{
    const unsigned char *c = (const unsigned char *)s;
    while (*c) {
        unsigned char b = *c;
        int n = b < 0x80 ? 0 : (b & 0xE0) == 0xC0 ? 1 : (b & 0xF0) == 0xE0 ? 2 : (b & 0xF8) == 0xF0 ? 3 : -1;
        if (n < 0 || (n == 1 && b < 0xC2) || (b == 0xF4 && c[1] > 0x8F) || b > 0xF4)
            return 0;
        if (n == 2 && ((b == 0xE0 && c[1] < 0xA0) || (b == 0xED && c[1] > 0x9F)))
            return 0;
        if (n == 3 && b == 0xF0 && c[1] < 0x90)
            return 0;
        for (int i = 1; i <= n; ++i)
            if ((c[i] & 0xC0) != 0x80)
                return 0;
        c += n + 1;
    }
    return 1;
}

/* -- what the host asked to be logged ----------------------------------------------------------- */


void ftq_filter_free(struct ftq_log_filter *f)
{
    for (size_t i = 0; i < f->n; ++i)
        free(f->categories[i]);
    free(f->categories);
    f->categories = NULL;
    f->n = 0;
}

/* SetDebugLogging's arguments into f: 1, or 0 with why[] (a NULL array or entry; f unchanged). */
int ftq_filter_set(struct ftq_log_filter *f, int on, size_t n, const char *const cat[], const char *call,
                   char *why, size_t wsize)
{
    if (n && !cat) {
        snprintf(why, wsize, "%s: categories is NULL for %zu categories", call, n);
        return 0;
    }
    for (size_t i = 0; i < n; ++i)
        if (!cat[i]) {
            snprintf(why, wsize, "%s: categories[%zu] is NULL", call, i);
            return 0;
        }
    char **kept = n ? (char **)calloc(n, sizeof *kept) : NULL;
    size_t made = 0;
    while (kept && made < n && (kept[made] = strdup(cat[made])))
        ++made;
    if (n && made < n) {
        while (made)
            free(kept[--made]);
        free(kept);
        snprintf(why, wsize, "%s: out of memory", call);
        return 0;
    }
    ftq_filter_free(f);
    f->on = on;
    f->n = n;
    f->categories = kept;
    return 1;
}

/* Whether a message goes on to the host: an error always (whatever it chose), else where logging
   is on, for every category or one it named. */
int ftq_filter_wants(const struct ftq_log_filter *f, int error, const char *category)
{
    if (error || (f->on && !f->n))
        return 1;
    for (size_t i = 0; f->on && category && i < f->n; ++i)
        if (strcmp(category, f->categories[i]) == 0)
            return 1;
    return 0;
}

/* -- registries of the pointers handed out (instances, FMU states) ------------------------------ */


/* 1 if p was added, with its owner and tag (0: every slot is taken) */
int ftq_add_owned(struct ftq_registry *r, void *p, void *owner, int tag)
{
    for (int i = 0; i < FTQ_SLOTS; ++i) {
        void *empty = NULL;
        if (atomic_compare_exchange_strong(&r->slot[i], &empty, p)) {
            r->owner[i] = owner;
            r->tag[i] = tag;
            int high = atomic_load(&r->high);
            while (high < i + 1 && !atomic_compare_exchange_weak(&r->high, &high, i + 1))
                ;
            return 1;
        }
    }
    return 0;
}

int ftq_add(struct ftq_registry *r, void *p) { return ftq_add_owned(r, p, NULL, 0); }

/* the tag p was added with (-1: p is not there) */
int ftq_tag(struct ftq_registry *r, const void *p)
{
    int high = atomic_load_explicit(&r->high, memory_order_acquire);
    for (int i = 0; p && i < high; ++i)
        if (atomic_load_explicit(&r->slot[i], memory_order_acquire) == p)
            return r->tag[i];
    return -1;
}

/* Take out one entry of ``owner``: it, or NULL when it has none left. */
void *ftq_take_owned(struct ftq_registry *r, const void *owner)
{
    int high = atomic_load(&r->high);
    for (int i = 0; i < high; ++i) {
        void *p = atomic_load(&r->slot[i]);
        if (p && r->owner[i] == owner && atomic_compare_exchange_strong(&r->slot[i], &p, NULL))
            return p;
    }
    return NULL;
}

int ftq_has(struct ftq_registry *r, const void *p)
{
    if (!p)
        return 0;
    int high = atomic_load_explicit(&r->high, memory_order_acquire);
    for (int i = 0; i < high; ++i)
        if (atomic_load_explicit(&r->slot[i], memory_order_acquire) == p)
            return 1;
    return 0;
}

/* 1 if p was there (and is removed) */
int ftq_remove(struct ftq_registry *r, void *p)
{
    int high = atomic_load(&r->high);
    for (int i = 0; i < high; ++i) {
        void *expected = p;
        if (p && atomic_compare_exchange_strong(&r->slot[i], &expected, NULL))
            return 1;
    }
    return 0;
}

/* -- FMU state bytes ---------------------------------------------------------------------------- */

static uint32_t ftq_crc_table[256];
static pthread_once_t ftq_crc_once = PTHREAD_ONCE_INIT;

static void ftq_crc_init(void)
{
    for (uint32_t i = 0; i < 256; ++i) {
        uint32_t c = i;
        for (int k = 0; k < 8; ++k)
            c = c & 1 ? 0xEDB88320u ^ (c >> 1) : c >> 1;
        ftq_crc_table[i] = c;
    }
}

/* CRC-32 (IEEE 802.3, as zlib.crc32) */
static uint32_t ftq_crc32(const unsigned char *b, size_t n)
{
    pthread_once(&ftq_crc_once, ftq_crc_init);
    uint32_t c = 0xFFFFFFFFu;
    for (size_t i = 0; i < n; ++i)
        c = ftq_crc_table[(c ^ b[i]) & 0xFF] ^ (c >> 8);
    return c ^ 0xFFFFFFFFu;
}

static uint64_t ftq_le(const unsigned char *b, int n)
{
    uint64_t v = 0;
    for (int i = n - 1; i >= 0; --i)
        v = v << 8 | b[i];
    return v;
}

/* Whether the n bytes b[] are an FMU state of this FMU (``guid``) in the frame of docs/FMU_STATE.md:
   "FTQSTATE", uint32 version 1, uint32 G, G bytes GUID, uint64 P, P bytes payload, uint32 CRC-32 of
   all before it, little-endian.  1, or 0 with why[]. */
int ftq_check_state(const void *bytes, size_t n, const char *guid, char *why, size_t wsize)
{
    const unsigned char *b = (const unsigned char *)bytes;
    if (n && !b) {
        snprintf(why, wsize, "the serialized state is NULL (size %zu)", n);
        return 0;
    }
    if (n < 8 || memcmp(b, "FTQSTATE", 8) != 0) {
        if (n >= 2 && b[0] == 0x80 && b[1] <= 5)
            snprintf(why, wsize, "the bytes are a Python pickle, the FMU state format of earlier ftq-fmu FMUs: "
                                 "refused, never unpickled (save the state again with this FMU)");
        else
            snprintf(why, wsize, "%zu bytes that are not an ftq-fmu FMU state (no FTQSTATE header)", n);
        return 0;
    }
    if (n < 16 + 8 + 4) {
        snprintf(why, wsize, "the state is truncated (%zu bytes)", n);
        return 0;
    }
    uint32_t version = (uint32_t)ftq_le(b + 8, 4);
    if (version != 1) {
        snprintf(why, wsize, "the state has format version %u; this FMU reads version 1", version);
        return 0;
    }
    uint64_t g = ftq_le(b + 12, 4);
    if (g > n - 28) {
        snprintf(why, wsize, "the state is truncated (%zu bytes, its GUID alone needs %llu)", n,
                 (unsigned long long)g);
        return 0;
    }
    uint64_t p = ftq_le(b + 16 + g, 8);
    if (p != n - 28 - g) {
        snprintf(why, wsize, "the state is %s: %zu bytes, its frame says %llu", p > n - 28 - g ? "truncated" : "too long",
                 n, (unsigned long long)(p + 28 + g));
        return 0;
    }
    uint32_t crc = (uint32_t)ftq_le(b + n - 4, 4);
    if (ftq_crc32(b, n - 4) != crc) {
        snprintf(why, wsize, "the state's checksum does not match: its bytes were changed");
        return 0;
    }
    if (g != strlen(guid) || memcmp(b + 16, guid, g) != 0) {
        snprintf(why, wsize, "the state belongs to another FMU (GUID %.*s; this FMU's is %s)", (int)(g < 200 ? g : 200),
                 (const char *)(b + 16), guid);
        return 0;
    }
    return 1;
}

/* The phase a state in the frame b[] (checked: ftq_check_state) was taken in, from its payload
   (docs/FMU_STATE.md; written with sorted keys and no spaces, so these keys appear only where the
   block writes them): 0 before initialisation (nothing built yet), 1 in initialisation mode, 2
   after it. */
int ftq_state_phase(const void *bytes, size_t n)
{
    const unsigned char *b = (const unsigned char *)bytes;
    size_t g = (size_t)ftq_le(b + 12, 4), start = 24 + g, end = n - 4;
    const char *p = (const char *)b + start;
    size_t len = end - start;
    int built = !(memmem(p, len, "\"attributes\":{}", 15) && memmem(p, len, "\"cores\":{}", 10) &&
                  memmem(p, len, "\"rebuilt\":[]", 12));
    if (memmem(p, len, "\"_initializing\":true", 20))
        return 1;
    return built ? 2 : 0;
}

/* -- one lock for the process --------------------------------------------------------------------- */

/* The lock every ftq-fmu FMU of this process takes to start the interpreter and to instantiate:
   ftq_fmu_process_lock of the first exit fix (libftq_exitfix.so, beside each FMU's loader) loaded
   into the global scope, whichever FMU loaded it (dlopen RTLD_GLOBAL appends to the global scope
   in order, so every FMU finds the same one).  ``folder``: this FMU's binaries folder. */
pthread_mutex_t *ftq_process_lock(const char *folder)
{
    static pthread_mutex_t fallback = PTHREAD_RECURSIVE_MUTEX_INITIALIZER_NP;
    static pthread_mutex_t *_Atomic found;
    pthread_mutex_t *lock = atomic_load(&found);
    if (lock)
        return lock;
    char path[4200];
    snprintf(path, sizeof path, "%slibftq_exitfix.so", folder);
    dlopen(path, RTLD_NOW | RTLD_GLOBAL);
    lock = (pthread_mutex_t *)dlsym(RTLD_DEFAULT, "ftq_fmu_process_lock");
    if (!lock)
        lock = &fallback;
    atomic_store(&found, lock);
    return lock;
}

static int ftq_finite(double x) { return isfinite(x); }

/* An experiment's times (FMI 2.0 fmi2SetupExperiment, FMI 3.0 fmi3EnterInitializationMode): 1, or
   0 with why[] naming the argument of ``call``. */
int ftq_check_experiment(const char *call, int tolerance_defined, double tolerance, double start,
                         int stop_defined, double stop, char *why, size_t wsize)
{
    if (!ftq_finite(start))
        snprintf(why, wsize, "%s: startTime is %g", call, start);
    else if (tolerance_defined && !(tolerance > 0 && ftq_finite(tolerance)))
        snprintf(why, wsize, "%s: tolerance is %g", call, tolerance);
    else if (stop_defined && !(ftq_finite(stop) && stop >= start))
        snprintf(why, wsize, "%s: stopTime %g is not a time at or after startTime %g", call, stop, start);
    else
        return 1;
    return 0;
}

/* A communication step (fmi2DoStep, fmi3DoStep): from a finite time by a positive finite step to a
   finite end.  1, or 0 with why[]. */
int ftq_check_step(const char *call, double t, double h, char *why, size_t wsize)
{
    if (!ftq_finite(t))
        snprintf(why, wsize, "%s: currentCommunicationPoint is %g", call, t);
    else if (!(h > 0) || !ftq_finite(h))
        snprintf(why, wsize, "%s: communicationStepSize is %g; it must be positive and finite", call, h);
    else if (!ftq_finite(t + h))
        snprintf(why, wsize, "%s: the step from %g by %g ends at %g", call, t, h, t + h);
    else
        return 1;
    return 0;
}
