/*
 * pythonfmu_exitfix.c: a work-around for a use-after-free at process exit in pythonfmu's binary (0.6.6, 0.7.0)
 * (quirks.py, loaded with RTLD_GLOBAL before the first such FMU's binary).
 *
 * The pythonfmu binary keeps its interpreter state in a global std::shared_ptr<pythonfmu::PyState>
 * and resets it from an ELF destructor.  At exit the C++ static destructor of that same global runs
 * first (registered with __cxa_atexit) and frees the control block; the ELF destructor then
 * decrements the count inside the freed block, and glibc may abort the host.  The binary takes the
 * address of that destructor from its GOT (interposable): defined here as a no-op, the ELF
 * destructor's reset releases the state once, properly.
 */
void _ZNSt10shared_ptrIN9pythonfmu7PyStateEED1Ev(void *self);
void _ZNSt10shared_ptrIN9pythonfmu7PyStateEED1Ev(void *self) { (void)self; }
