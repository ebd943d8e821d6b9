/*
 * ftq_python.c: the part of the FMUs' native loaders that FMI 2.0 (ftq_loader.c) and FMI 3.0
 * (ftq_loader3.c) share (declared in ftq_python.h): making a CPython runtime available in the host
 * process (ensure_python: the host's own, FTQ_FMU_LIBPYTHON, the carried interpreter, or the
 * recorded one; see ftq_loader.c) and opening the pythonfmu binary beside the loader with the exit
 * fix (ftq_open_pythonfmu).  Linked into each loader's binary, which it finds with own_binary.
 */
#define _GNU_SOURCE

#include <dlfcn.h>
#include <elf.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <wchar.h>

#include <unistd.h>

#include "ftq_guard.h"
#include "ftq_python.h"

#ifdef FTQ_CARRIED_LIB
#define PY_SSIZE_T_CLEAN
#include <Python.h> /* PyConfig, PyPreConfig, PyStatus of the carried version: types only */
#endif

#ifndef FTQ_MODEL
#error "FTQ_MODEL (the model identifier) must be defined"
#endif
#ifndef FTQ_LIBPYTHON
#define FTQ_LIBPYTHON ""
#endif
#ifndef FTQ_LIBPYTHON_SONAME
#define FTQ_LIBPYTHON_SONAME ""
#endif
#ifndef FTQ_PYTHONHOME
#define FTQ_PYTHONHOME ""
#endif

/* The link namespace of the interpreter this FMU runs in when it has one of its own (see
   open_isolated), 0 when it runs in the host's (or a process-wide one). */
static long own_namespace;
/* that interpreter's PyGILState_Ensure, PyGILState_Release and PyEval_SaveThread (ftq_fmu_enter) */
static int (*own_ensure)(void);
static void (*own_release)(int);
static void *(*own_save)(void);
static void *own_lib; /* the libpython of this FMU's own interpreter, in its namespace */

/* "3.11" from ".../libpython3.11.so.1.0" into version[]; 0 if the name says no version. */
static int python_version(const char *path, char *version, size_t size)
{
    const char *base = strrchr(path, '/');
    const char *v = strstr(base ? base : path, "libpython");
    if (!v)
        return 0;
    v += strlen("libpython");
    size_t n = 0;
    while (v[n] && (v[n] == '.' || (v[n] >= '0' && v[n] <= '9')) && n + 1 < size)
        ++n;
    while (n && v[n - 1] == '.') /* "3.11.so": the dot before "so" */
        --n;
    if (!n || !strchr(v, '.'))
        return 0;
    memcpy(version, v, n);
    version[n] = 0;
    return strchr(version, '.') != NULL;
}

/* Whether <home>/lib/python<version> holds the standard library (its encodings package). */
static int has_stdlib(const char *home, const char *version)
{
    char probe[4096];
    snprintf(probe, sizeof probe, "%s/lib/python%s/encodings/__init__.py", home, version);
    FILE *f = fopen(probe, "r");
    if (f) {
        fclose(f);
        return 1;
    }
    char digits[16] = "";
    size_t k = 0;
    for (const char *c = version; *c && k + 1 < sizeof digits; ++c)
        if (*c != '.')
            digits[k++] = *c;
    digits[k] = 0;
    snprintf(probe, sizeof probe, "%s/lib/python%s.zip", home, digits); /* a zipped standard library */
    f = fopen(probe, "r");
    if (f) {
        fclose(f);
        return 1;
    }
    return 0;
}

/* The file of the loaded object that holds ``address`` into path[]; 0 if dladdr cannot tell. */
static int object_file(const void *address, char *path, size_t size)
{
    Dl_info info;
    if (!address || !dladdr(address, &info) || !info.dli_fname)
        return 0;
    snprintf(path, size, "%s", info.dli_fname);
    return 1;
}

/* This loader's binary (the object this function is linked into) into path[]; 0 if it cannot
   locate itself. */
static int own_binary(char *path, size_t size) { return object_file((const void *)&own_binary, path, size); }

/* The home for the interpreter of the library at path (see ftq_loader.c); NULL, with tried[] filled,
   if no candidate holds its standard library.  "" when the version cannot be told (no check). */
static const char *choose_home(void *lib, const char *path, char *tried, size_t size)
{
    static char found[4096];
    char version[16];
    char where[4096]; /* where the library really is (a bare soname was found on the search path) */
    if (object_file(dlsym(lib, "Py_IsInitialized"), where, sizeof where))
        path = where;
    if (!python_version(path, version, sizeof version))
        return "";
    char prefix[4096] = "";
    char *real = realpath(path, NULL);
    if (real) {
        char *slash = strrchr(real, '/');
        if (slash) {
            *slash = 0;
            size_t n = strlen(real);
            if (n >= 4 && strcmp(real + n - 4, "/lib") == 0) {
                real[n - 4] = 0;
                snprintf(prefix, sizeof prefix, "%s", real);
            }
        }
        free(real);
    }
    char env[4096] = "";
    if (getenv("PYTHONHOME")) { /* PYTHONHOME may be prefix:exec_prefix */
        snprintf(env, sizeof env, "%s", getenv("PYTHONHOME"));
        char *colon = strchr(env, ':');
        if (colon)
            *colon = 0;
    }
    const char *candidates[3] = {env, prefix, FTQ_PYTHONHOME};
    tried[0] = 0;
    for (int i = 0; i < 3; ++i) {
        const char *home = candidates[i];
        if (!*home)
            continue;
        if (has_stdlib(home, version)) {
            snprintf(found, sizeof found, "%s", home);
            return found;
        }
        size_t used = strlen(tried);
        snprintf(tried + used, size - used, "\n  %s/lib/python%s%s", home, version, i == 0 ? " (PYTHONHOME)" : "");
        if (i == 0)
            break; /* an explicit PYTHONHOME is the only candidate */
    }
    return NULL;
}

/* The folder of this binary into dir[] (with its trailing slash); 0 if it cannot locate itself. */
int ftq_own_folder(char *dir, size_t size)
{
    if (!own_binary(dir, size))
        return 0;
    char *slash = strrchr(dir, '/');
    if (slash)
        slash[1] = 0;
    else
        dir[0] = 0;
    return 1;
}

/* The namespace's pthread keys (64 x namespace and up, see open_isolated) keep their values in the
   thread's second-level block of key slots, which the libc that first sets a key there allocates;
   at a thread's exit the host's libc frees that block.  Allocated by the namespace's libc, it would
   be freed by the other allocator: "double free or corruption" in every thread that ran the
   interpreter and then ended.  So the host's libc allocates it: host_block_key is a key of the
   host's own in that block, set on each thread (ftq_thread_ready) before the interpreter first runs
   there: one of the block's last four slots (the namespace's few keys take its first ones), found by
   creating keys up to there and deleting all the others at once (reserve_host_block). */
static pthread_key_t host_block_key;
static int have_host_block_key;

/* The namespace's libc keeps per-thread pointers to its character tables (isalpha, tolower, strtod
   read them), which a thread's start sets, but only in the libc that started the thread: the
   host's.  On any thread but the one that opened the namespace they stay NULL, and the interpreter
   died of SIGSEGV there at its first use of one (in the parser, under pythonfmu's instantiate).  So
   the namespace's own __ctype_init sets them on each thread (ftq_thread_ready). */
static void (*own_ctype_init)(void);

/* Before the FMU's own interpreter first runs on the calling thread: the host's block of key slots
   (reserve_host_block) and the namespace's character tables (own_ctype_init). */
void ftq_thread_ready(void)
{
    static __thread int ready;
    if (!ready && own_namespace) {
        if (have_host_block_key)
            pthread_setspecific(host_block_key, (void *)1);
        if (own_ctype_init)
            own_ctype_init();
        ready = 1;
    }
}

#ifdef FTQ_CARRIED_LIB
/* <folder of this binary>/../../resources/python into home[]; 0 if the loader cannot locate itself. */
static int carried_home(char *home, size_t size)
{
    char self[4096];
    if (!own_binary(self, sizeof self))
        return 0;
    char *real = realpath(self, NULL);
    if (!real)
        return 0;
    for (int up = 0; up < 3; ++up) { /* binaries/linux64/<model>.so -> the FMU's folder */
        char *slash = strrchr(real, '/');
        if (slash)
            *slash = 0;
    }
    snprintf(home, size, "%s/resources/python", real);
    free(real);
    return 1;
}

/* Whether every loadable segment of the ELF file at path lies inside the file: dlopen of a truncated
   library (an interrupted copy or download) maps pages past its end and dies of SIGBUS. */
static int elf_complete(const char *path, char *why, size_t size)
{
    FILE *f = fopen(path, "rb");
    if (!f) {
        snprintf(why, size, "cannot open it");
        return 0;
    }
    Elf64_Ehdr eh;
    int ok = fread(&eh, sizeof eh, 1, f) == 1 && memcmp(eh.e_ident, ELFMAG, SELFMAG) == 0 &&
             eh.e_ident[EI_CLASS] == ELFCLASS64 && eh.e_phentsize == sizeof(Elf64_Phdr);
    if (!ok) {
        snprintf(why, size, "not a 64-bit ELF library");
        fclose(f);
        return 0;
    }
    fseek(f, 0, SEEK_END);
    long length = ftell(f);
    for (int i = 0; ok && i < eh.e_phnum; ++i) {
        Elf64_Phdr ph;
        ok = fseek(f, (long)(eh.e_phoff + (Elf64_Off)i * sizeof ph), SEEK_SET) == 0 && fread(&ph, sizeof ph, 1, f) == 1;
        if (ok && ph.p_type == PT_LOAD && ph.p_offset + ph.p_filesz > (Elf64_Off)length) {
            snprintf(why, size, "truncated: %ld bytes, a segment ends at byte %llu", length,
                     (unsigned long long)(ph.p_offset + ph.p_filesz));
            ok = 0;
        } else if (!ok) {
            snprintf(why, size, "its program headers cannot be read");
        }
    }
    fclose(f);
    return ok;
}

/* host_block_key, in the block of the namespace whose keys start at ``first`` (see host_block_key). */
static void reserve_host_block(long first)
{
    enum { MOST = 1100 };
    static pthread_key_t made[MOST];
    int n = 0;
    pthread_key_t key;
    while (n < MOST && pthread_key_create(&key, NULL) == 0) {
        if ((long)key >= first + 28 && (long)key < first + 32) { /* the block's end: the namespace's own keys
                                                                    start at its beginning */
            host_block_key = key;
            have_host_block_key = 1;
            break;
        }
        made[n++] = key;
        if ((long)key >= first + 32)
            break;
    }
    while (n > 0)
        pthread_key_delete(made[--n]);
}

#define FTQ_PY(ret, name, args) ret(*name) args = (ret(*) args)dlsym(lib, #name)

static int status_failed(PyStatus status, int (*exception)(PyStatus), char *message, size_t size, const char *what)
{
    if (!exception(status))
        return 0;
    snprintf(message, size, FTQ_MODEL ": the Python interpreter it carries did not start (%s): %s%s%s", what,
             status.func ? status.func : "", status.func ? ": " : "", status.err_msg ? status.err_msg : "exit");
    return 1;
}

/* Load the carried interpreter at path into a link namespace of its own (dlmopen), so that it has
   its own lock and can step while other FMUs step (FTQ_FMU_OWN_INTERPRETER=1, set by a master that
   steps on threads).  The namespace's first object is libftq_namespace.so, the exit fix linked to
   that libpython: what it and libpython define is that namespace's global scope, where pythonfmu's
   binary and the interpreter's extension modules find the Py* functions (dlmopen does not take
   RTLD_GLOBAL).  That namespace has a libc of its own, which numbers its pthread keys from 0 like the
   host's while both keep the values in the same per-thread slots: the first 64 x namespace keys are
   taken there first, so the interpreter's keys (its thread states) never meet the host's.  NULL
   with message[] saying why: no namespace left (glibc has 16, fewer where static TLS runs out:
   GLIBC_TUNABLES=glibc.rtld.nns=16 reserves room for all). */
static void *open_isolated(const char *path, char *message, size_t size)
{
    char shim[4096];
    if (!ftq_own_folder(shim, sizeof shim - 32)) {
        snprintf(message, size, FTQ_MODEL ": cannot locate its own binary (dladdr failed)");
        return NULL;
    }
    strcat(shim, "libftq_namespace.so");
    void *first = dlmopen(LM_ID_NEWLM, shim, RTLD_NOW | RTLD_LOCAL);
    if (!first) {
        snprintf(message, size, FTQ_MODEL ": no link namespace of its own for its interpreter: %s", dlerror());
        return NULL;
    }
    Lmid_t id = 0;
    void *lib = NULL;
    if (dlinfo(first, RTLD_DI_LMID, &id) == 0)
        lib = dlmopen(id, path, RTLD_NOW | RTLD_LOCAL); /* already there: the shim needs it */
    int (*key_create)(pthread_key_t *, void (*)(void *)) =
        lib ? (int (*)(pthread_key_t *, void (*)(void *)))dlsym(lib, "pthread_key_create") : NULL;
    void (*ctype_init)(void) = lib ? (void (*)(void))dlsym(lib, "__ctype_init") : NULL;
    pthread_key_t key = 0;
    int ok = key_create != NULL && ctype_init != NULL;
    while (ok && (long)key + 1 < 64L * (long)id)
        ok = key_create(&key, NULL) == 0;
    if (!ok) {
        snprintf(message, size, FTQ_MODEL ": the link namespace %ld for its interpreter is unusable (%s)", (long)id,
                 !lib          ? dlerror()
                 : !ctype_init ? "its libc has no __ctype_init"
                               : "its pthread keys cannot be set aside");
        return NULL;
    }
    own_namespace = (long)id;
    own_ctype_init = ctype_init;
    reserve_host_block(64L * (long)id);
    return lib;
}

/* The process-wide record of the interpreter FMUs share in a host whose Python is too old
   (ftq_exitfix.c): found in the global scope, where ftq_process_lock put the first exit fix. */
struct ftq_shared_interpreter {
    long lmid;
    void *lib;
    char version[16];
    pthread_key_t host_block_key;
    int have_host_block_key;
    pthread_t thread;
};

static struct ftq_shared_interpreter *shared_record(void)
{
    return (struct ftq_shared_interpreter *)dlsym(RTLD_DEFAULT, "ftq_fmu_shared_interpreter");
}

/* Run in the interpreter an FMU of this process (this one, loaded before, or another) started in a link namespace of its own (the
   same CPython version): its standard library gets this FMU's carried modules too (appended to
   sys.path).  1 with message[] saying so; 0 if there is none to share. */
static int adopt_shared(char *message, size_t size)
{
    struct ftq_shared_interpreter *shared = shared_record();
    char home[4096];
    if (!shared || !shared->lmid || strcmp(shared->version, FTQ_CARRIED_VERSION) != 0 ||
        !carried_home(home, sizeof home))
        return 0;
    void *lib = shared->lib;
    FTQ_PY(int, PyGILState_Ensure, (void));
    FTQ_PY(void, PyGILState_Release, (int));
    FTQ_PY(void *, PyEval_SaveThread, (void));
    FTQ_PY(PyObject *, PySys_GetObject, (const char *));
    FTQ_PY(PyObject *, PyUnicode_DecodeFSDefault, (const char *));
    FTQ_PY(int, PyList_Append, (PyObject *, PyObject *));
    FTQ_PY(int, PySequence_Contains, (PyObject *, PyObject *));
    FTQ_PY(void, Py_DecRef, (PyObject *));
    void (*ctype_init)(void) = (void (*)(void))dlsym(lib, "__ctype_init");
    if (!PyGILState_Ensure || !PyGILState_Release || !PyEval_SaveThread || !PySys_GetObject ||
        !PyUnicode_DecodeFSDefault || !PyList_Append || !PySequence_Contains || !Py_DecRef || !ctype_init)
        return 0;
    own_namespace = shared->lmid;
    own_lib = lib;
    own_ctype_init = ctype_init;
    host_block_key = shared->host_block_key;
    have_host_block_key = shared->have_host_block_key;
    own_ensure = PyGILState_Ensure;
    own_release = PyGILState_Release;
    own_save = PyEval_SaveThread;
    ftq_thread_ready();
    int gil = PyGILState_Ensure();
    PyObject *path = PySys_GetObject("path"); /* borrowed */
    const char *folders[2] = {"lib/python" FTQ_CARRIED_VERSION, "lib/python" FTQ_CARRIED_VERSION "/lib-dynload"};
    for (int i = 0; path && i < 2; ++i) {
        char folder[4200];
        snprintf(folder, sizeof folder, "%s/%s", home, folders[i]);
        PyObject *text = PyUnicode_DecodeFSDefault(folder);
        if (text) { /* once: a loader loaded again (a host that unloads it with each instance) adopts again */
            if (PySequence_Contains(path, text) == 0)
                PyList_Append(path, text);
            Py_DecRef(text);
        }
    }
    PyGILState_Release(gil);
    snprintf(message, size,
             FTQ_MODEL ": runs in the Python " FTQ_CARRIED_VERSION " interpreter an FMU of this process started earlier "
                       "from what it carries, in link namespace %ld (shared: the host's Python is older than 3.10)",
             own_namespace);
    return 1;
}

/* After this FMU started its own interpreter for a host whose Python is too old: the record that
   lets every later FMU and loader share it (under the process lock). */
static void publish_shared(void)
{
    struct ftq_shared_interpreter *shared = shared_record();
    if (!shared || shared->lmid || !own_namespace || !own_lib)
        return;
    shared->lib = own_lib;
    snprintf(shared->version, sizeof shared->version, "%s", FTQ_CARRIED_VERSION);
    shared->host_block_key = host_block_key;
    shared->have_host_block_key = have_host_block_key;
    shared->thread = pthread_self();
    shared->lmid = own_namespace;
}

/* Start the carried interpreter (isolated: in a link namespace of its own, open_isolated); -1 if this
   FMU carries none, else 1 (started) or 0 (message[] says why). */
static int start_carried(char *message, size_t size, int isolated)
{
    char home[4096], path[4096];
    if (!carried_home(home, sizeof home))
        return -1;
    snprintf(path, sizeof path, "%s/lib/%s", home, FTQ_CARRIED_LIB);
    if (access(path, R_OK) != 0)
        return -1;
    char why[512];
    if (!elf_complete(path, why, sizeof why)) {
        snprintf(message, size, FTQ_MODEL ": cannot load the Python interpreter it carries, %s: %s", path, why);
        return 0;
    }
    void *lib = isolated ? open_isolated(path, message, size) : dlopen(path, RTLD_NOW | RTLD_GLOBAL);
    if (!lib) {
        if (!isolated)
            snprintf(message, size, FTQ_MODEL ": cannot load the Python interpreter it carries, %s: %s", path,
                     dlerror());
        return 0;
    }
    FTQ_PY(void, PyPreConfig_InitIsolatedConfig, (PyPreConfig *));
    FTQ_PY(PyStatus, Py_PreInitialize, (const PyPreConfig *));
    FTQ_PY(void, PyConfig_InitIsolatedConfig, (PyConfig *));
    FTQ_PY(PyStatus, PyConfig_SetBytesString, (PyConfig *, wchar_t **, const char *));
    FTQ_PY(PyStatus, PyWideStringList_Append, (PyWideStringList *, const wchar_t *));
    FTQ_PY(PyStatus, Py_InitializeFromConfig, (const PyConfig *));
    FTQ_PY(void, PyConfig_Clear, (PyConfig *));
    FTQ_PY(int, PyStatus_Exception, (PyStatus));
    FTQ_PY(void *, PyEval_SaveThread, (void));
    FTQ_PY(wchar_t *, Py_DecodeLocale, (const char *, size_t *));
    FTQ_PY(void, PyMem_RawFree, (void *));
    if (!Py_DecodeLocale || !PyMem_RawFree || !PyPreConfig_InitIsolatedConfig || !Py_PreInitialize || !PyConfig_InitIsolatedConfig ||
        !PyConfig_SetBytesString || !PyWideStringList_Append || !Py_InitializeFromConfig || !PyConfig_Clear ||
        !PyStatus_Exception || !PyEval_SaveThread) {
        snprintf(message, size, FTQ_MODEL ": %s is not the CPython " PY_VERSION " runtime it was built with", path);
        return 0;
    }
    PyPreConfig pre;
    PyPreConfig_InitIsolatedConfig(&pre);
    pre.utf8_mode = 1; /* the host's locale does not choose the encodings */
    if (status_failed(Py_PreInitialize(&pre), PyStatus_Exception, message, size, "pre-initialisation"))
        return 0;
    PyConfig config;
    PyConfig_InitIsolatedConfig(&config);
    config.install_signal_handlers = 0;
    config.site_import = 0;
    config.write_bytecode = 0;
    config.parse_argv = 0;
    config.module_search_paths_set = 1;
    char folders[2][4096];
    snprintf(folders[0], sizeof folders[0], "%s/lib/python%s", home, FTQ_CARRIED_VERSION);
    snprintf(folders[1], sizeof folders[1], "%s/lib/python%s/lib-dynload", home, FTQ_CARRIED_VERSION);
    int failed = status_failed(PyConfig_SetBytesString(&config, &config.home, home), PyStatus_Exception, message,
                               size, "home") ||
                 status_failed(PyConfig_SetBytesString(&config, &config.program_name, FTQ_MODEL), PyStatus_Exception,
                               message, size, "program name");
    for (int i = 0; i < 2 && !failed; ++i) {
        /* decoded by Python itself, pre-initialised in UTF-8 mode: the bytes as UTF-8 (undecodable
           ones kept by surrogateescape), whatever locale the host has set, or none (mbstowcs in the
           "C" locale of a host that never calls setlocale cannot decode a non-ASCII folder) */
        wchar_t *wide = Py_DecodeLocale(folders[i], NULL);
        if (!wide) {
            snprintf(message, size, FTQ_MODEL ": the path %s cannot be decoded", folders[i]);
            failed = 1;
        } else {
            failed = status_failed(PyWideStringList_Append(&config.module_search_paths, wide), PyStatus_Exception,
                                   message, size, "search path");
            PyMem_RawFree(wide);
        }
    }
    ftq_thread_ready(); /* the interpreter starts on this thread */
    if (!failed)
        failed = status_failed(Py_InitializeFromConfig(&config), PyStatus_Exception, message, size, home);
    PyConfig_Clear(&config);
    if (failed)
        return 0;
    PyEval_SaveThread(); /* release the GIL: pythonfmu takes it per call (PyGILState_Ensure) */
    if (isolated) {
        own_lib = lib;
        own_ensure = (int (*)(void))dlsym(lib, "PyGILState_Ensure");
        own_release = (void (*)(int))dlsym(lib, "PyGILState_Release");
        own_save = PyEval_SaveThread;
    }
    if (own_namespace)
        snprintf(message, size,
                 FTQ_MODEL ": started the Python " PY_VERSION " interpreter it carries, home %s, in link namespace %ld "
                           "(an interpreter of its own)",
                 home, own_namespace);
    else
        snprintf(message, size, FTQ_MODEL ": started the Python " PY_VERSION " interpreter it carries, home %s", home);
    return 1;
}
#else
static int adopt_shared(char *message, size_t size)
{
    (void)message;
    (void)size;
    return 0; /* a light build: it carries no interpreter to share one with */
}
static void publish_shared(void) {}
static int start_carried(char *message, size_t size, int isolated)
{
    (void)message;
    (void)size;
    (void)isolated;
    return -1; /* a light build: it carries no interpreter */
}
#endif

/* The version of the Python the host process runs, if it runs one older than the FMU's code needs
   (3.10): "3.9.18 ..."; NULL otherwise.  Its interpreter cannot run the slave: the FMU then starts
   the one it carries, in a link namespace of its own. */
static const char *host_python_too_old(void)
{
    const char *(*version)(void) = (const char *(*)(void))dlsym(RTLD_DEFAULT, "Py_GetVersion");
    if (!version || !dlsym(RTLD_DEFAULT, "Py_IsInitialized"))
        return NULL;
    const char *forced = getenv("FTQ_FMU_HOST_PYTHON_TOO_OLD"); /* the tests, on a machine with no 3.8 or 3.9 */
    if (forced && strcmp(forced, "1") == 0)
        return "(any, as FTQ_FMU_HOST_PYTHON_TOO_OLD=1 asks)";
    const char *text = version();
    int major = 0, minor = 0;
    if (!text || sscanf(text, "%d.%d", &major, &minor) != 2)
        return NULL;
    return major < 3 || (major == 3 && minor < 10) ? text : NULL;
}

/* Make a CPython runtime available with global symbols; message[] says what happened. */
static int ensure_python(char *message, size_t size)
{
    const char *own = getenv("FTQ_FMU_OWN_INTERPRETER"); /* a master that steps FMUs on threads asks */
    const char *old = host_python_too_old();
    char why[1024] = "";
    int threads = own && strcmp(own, "1") == 0; /* a master's threads: an interpreter per FMU */
    if (old && !threads && adopt_shared(message, size))
        return 1;
    if (threads || old) {
        int started = start_carried(message, size, 1);
        if (started == 1) {
            if (old && !threads)
                publish_shared();
            return 1;
        }
        own_namespace = 0; /* whatever was opened there stays unused */
        if (old) { /* its code would fail to import there (pythonfmu3 then crashes): refuse here */
            char first[64];
            snprintf(first, sizeof first, "%s", old);
            first[strcspn(first, " ")] = 0;
            snprintf(why, sizeof why, "%s", started < 0 ? "it carries none (a light build)" : message);
            snprintf(message, size,
                     FTQ_MODEL " needs CPython >= 3.10; the host runs Python %s, and the FMU could not start an "
                               "interpreter of its own: %s",
                     first, why);
            return 0;
        }
        snprintf(why, sizeof why, " (no interpreter of its own: %s)",
                 started < 0 ? "it carries none" : message);
    }
    if (dlsym(RTLD_DEFAULT, "Py_IsInitialized")) {
        snprintf(message, size, FTQ_MODEL ": using the Python runtime of the host process%s", why);
        return 1;
    }
    const char *chosen = getenv("FTQ_FMU_LIBPYTHON"); /* an explicit choice is the only candidate */
    if (!(chosen && *chosen)) {
        int carried = start_carried(message, size, 0);
        if (carried >= 0)
            return carried;
    }
    const char *candidates[3] = {chosen, FTQ_LIBPYTHON, FTQ_LIBPYTHON_SONAME};
    char tried[2048] = "";
    for (int i = 0; i < (chosen && *chosen ? 1 : 3); ++i) {
        const char *path = candidates[i];
        if (!path || !*path)
            continue;
        void *lib = dlopen(path, RTLD_NOW | RTLD_GLOBAL);
        if (lib) {
            char looked[2048];
            const char *home = choose_home(lib, path, looked, sizeof looked);
            if (!home) { /* starting it would abort the host: unload it and say why */
                dlclose(lib);
                snprintf(message, size,
                         FTQ_MODEL ": the Python runtime %s has no standard library in any of:%s\n"
                                   "Set PYTHONHOME to the prefix of the Python that library belongs to "
                                   "(or FTQ_FMU_LIBPYTHON to another Python's library).",
                         path, looked);
                return 0;
            }
            if (!*home)
                home = NULL; /* a library name without a version: leave the search to Python */
            if (home) {
                /* Py_SetPythonHome keeps the pointer: a static buffer */
                static wchar_t whome[4096];
                void (*set_home)(const wchar_t *) = (void (*)(const wchar_t *))dlsym(lib, "Py_SetPythonHome");
                if (set_home && mbstowcs(whome, home, 4095) != (size_t)-1)
                    set_home(whome);
                else
                    setenv("PYTHONHOME", home, 0);
            }
            /* Start the interpreter here (no signal handlers: the host owns them) and release the
               GIL.  pythonfmu then finds it initialised and never finalises it: Py_Finalize at
               unload corrupts the heap with numpy loaded (measured: abort in libgfortran's fini). */
            void (*init)(int) = (void (*)(int))dlsym(lib, "Py_InitializeEx");
            void *(*save)(void) = (void *(*)(void))dlsym(lib, "PyEval_SaveThread");
            if (!init || !save) {
                snprintf(message, size, FTQ_MODEL ": %s is not a CPython runtime", path);
                return 0;
            }
            init(0);
            save();
            snprintf(message, size, FTQ_MODEL ": loaded the Python runtime %s%s%s%s", path,
                     i == 0 ? " (from FTQ_FMU_LIBPYTHON)" : "", home ? ", home " : "", home ? home : "");
            return 1;
        }
        size_t used = strlen(tried);
        snprintf(tried + used, sizeof tried - used, "\n  %s: %s", path, dlerror());
    }
    snprintf(message, size,
             FTQ_MODEL " needs the CPython shared library it was built with (" FTQ_LIBPYTHON_SONAME
                       "), and none could be loaded:%s\n"
                       "Install that Python (with its shared library), or set FTQ_FMU_LIBPYTHON to the "
                       "full path of a libpython3.x.so (CPython 3.10 or newer).",
             tried);
    return 0;
}

/* dlopen <dir of this library>/libftq_exitfix.so, then <FTQ_MODEL>.pythonfmu.so: its handle, or NULL. */
void *ftq_open_pythonfmu(char *message, size_t size)
{
    char path[4096];
    if (!own_binary(path, sizeof path)) {
        snprintf(message, size, FTQ_MODEL ": cannot locate its own binary (dladdr failed)");
        return NULL;
    }
    char *slash = strrchr(path, '/');
    size_t dir = slash ? (size_t)(slash - path + 1) : 0;
    if (own_namespace) { /* beside its interpreter; the exit fix is that namespace's first object */
        snprintf(path + dir, sizeof path - dir, "%s", FTQ_MODEL ".pythonfmu.so");
        void *lib = dlmopen((Lmid_t)own_namespace, path, RTLD_NOW | RTLD_LOCAL);
        if (!lib)
            snprintf(message, size, FTQ_MODEL ": cannot load the pythonfmu binary %s: %s", path, dlerror());
        return lib;
    }
    snprintf(path + dir, sizeof path - dir, "%s", "libftq_exitfix.so");
    if (!dlopen(path, RTLD_NOW | RTLD_GLOBAL)) { /* see ftq_exitfix.c */
        snprintf(message, size, FTQ_MODEL ": cannot load %s: %s", path, dlerror());
        return NULL;
    }
    snprintf(path + dir, sizeof path - dir, "%s", FTQ_MODEL ".pythonfmu.so");
    void *lib = dlopen(path, RTLD_NOW | RTLD_LOCAL);
    if (!lib) {
        snprintf(message, size, FTQ_MODEL ": cannot load the pythonfmu binary %s: %s", path, dlerror());
        return NULL;
    }
    return lib;
}

static int loaded; /* 1 once a runtime is there and the exporter's binary and its entry points are resolved */

/* For a master that steps FMUs on threads: the link namespace of this FMU's own interpreter (its
   lock is its own), 0 if it runs in the host's interpreter, -1 before one is started. */
long ftq_fmu_interpreter(void) { return loaded ? own_namespace : -1; }

/* For a master that calls this FMU several times in a row (set, step, get) from a thread of its
   own: ftq_fmu_enter takes the lock of the FMU's own interpreter for the calling thread (giving the
   thread a thread state there the first time, kept for the thread's life) and returns a token for
   ftq_fmu_leave, which drops it.  In between, pythonfmu's own PyGILState_Ensure / Release around
   each call only count: the lock changes hands once, not on every call, and no thread state is
   created and destroyed per call.  Both do nothing for an FMU in the host's interpreter. */
int ftq_fmu_enter(void)
{
    static __thread int attached;
    if (!loaded || !own_namespace || !own_ensure || !own_release)
        return -1;
    ftq_thread_ready();
    if (!attached) { /* a thread state of its own there, kept (its count stays above zero) */
        own_ensure();
        own_save();
        attached = 1;
    }
    return own_ensure();
}
void ftq_fmu_leave(int token)
{
    if (token >= 0 && own_release)
        own_release(token);
}

/* pythonfmu and pythonfmu3 put the resources folder in front of sys.path at every instantiate,
   with a reference of their own to that string that they never drop: an entry more in sys.path for
   each instance (pythonfmu3), a string more in memory for each (both).  After the exporter's
   instantiate (the caller holds the process lock): an entry at sys.path[0] that repeats a later one
   is removed, and where nothing but that list and the exporter's lost reference holds the string,
   that reference is dropped too, so the string is freed.  Errors change nothing and are cleared. */
void ftq_forget_repeated_path(void)
{
    typedef void *O;
    void *lib = own_namespace && own_lib ? own_lib : RTLD_DEFAULT;
#define FTQ_API(ret, name, args) ret(*name) args = (ret(*) args)dlsym(lib, #name)
    FTQ_API(int, PyGILState_Ensure, (void));
    FTQ_API(void, PyGILState_Release, (int));
    FTQ_API(O, PySys_GetObject, (const char *));
    FTQ_API(ssize_t, PyList_Size, (O));
    FTQ_API(O, PyList_GetItem, (O, ssize_t));
    FTQ_API(int, PyObject_RichCompareBool, (O, O, int));
    FTQ_API(O, PyObject_CallOneArg, (O, O));
    FTQ_API(ssize_t, PyLong_AsSsize_t, (O));
    FTQ_API(int, PySequence_DelItem, (O, ssize_t));
    FTQ_API(void, Py_IncRef, (O));
    FTQ_API(void, Py_DecRef, (O));
    FTQ_API(void, PyErr_Clear, (void));
#undef FTQ_API
    if (!PyGILState_Ensure || !PyGILState_Release || !PySys_GetObject || !PyList_Size || !PyList_GetItem ||
        !PyObject_RichCompareBool || !PyObject_CallOneArg || !PyLong_AsSsize_t || !PySequence_DelItem || !Py_IncRef ||
        !Py_DecRef || !PyErr_Clear)
        return;
    int gil = PyGILState_Ensure();
    O path = PySys_GetObject("path"), count = PySys_GetObject("getrefcount"); /* borrowed */
    ssize_t n = path ? PyList_Size(path) : 0;
    int repeated = 0, failed = n < 0;
    O first = n > 1 ? PyList_GetItem(path, 0) : NULL;
    for (ssize_t i = 1; first && i < n && !repeated && !failed; ++i) {
        int same = PyObject_RichCompareBool(first, PyList_GetItem(path, i), 2 /* Py_EQ */);
        failed = same < 0;
        repeated = same == 1;
    }
    if (repeated) {
        Py_IncRef(first); /* ours, while it is looked at */
        O refs = count ? PyObject_CallOneArg(count, first) : NULL;
        ssize_t held = refs ? PyLong_AsSsize_t(refs) : -1; /* the list's, the lost one and ours: 3 */
        if (refs)
            Py_DecRef(refs);
        failed = PySequence_DelItem(path, 0) != 0 || held < 0;
        if (!failed && held == 3)
            Py_DecRef(first); /* the exporter's */
        Py_DecRef(first);
    }
    if (failed)
        PyErr_Clear();
    PyGILState_Release(gil);
}

/* What both loaders' instantiate functions do first, once per process: make a runtime available
   (ensure_python), tell ``started`` (with ``ctx``) what was started, then ``load`` the exporter's
   binary.  A failure is remembered: a half-started runtime is never retried.  1 when ready; else 0
   with the reason in message[]. */
int ftq_start_once(int (*load)(char *, size_t), void (*started)(void *, const char *), void *ctx, char *message,
                   size_t size)
{
    static char failure[8192];
    char folder[4096] = "";
    ftq_own_folder(folder, sizeof folder);
    pthread_mutex_t *lock = ftq_process_lock(folder); /* one start for the process, whichever FMU asks */
    pthread_mutex_lock(lock);
    int ok = loaded;
    if (!ok && failure[0]) {
        snprintf(message, size, "%s", failure);
    } else if (!ok) {
        ok = ensure_python(message, size);
        if (ok)
            started(ctx, message);
        ok = ok && load(message, size);
        loaded = ok;
        if (!ok)
            snprintf(failure, sizeof failure, "%s", message);
    }
    pthread_mutex_unlock(lock);
    return ok;
}
