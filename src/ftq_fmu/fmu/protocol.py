"""How this project's self-contained FMUs start an interpreter of their own, for the master's
threads (``sspmaster.interpreters``): the loader (``native/ftq_python.c``) starts the interpreter
the FMU carries in a link namespace of its own when ``FTQ_FMU_OWN_INTERPRETER=1`` while it is
instantiated, and exports the functions that name that interpreter and take its lock."""

from sspmaster.interpreters import InterpreterProtocol

PROTOCOL = InterpreterProtocol(
    name="ftq-fmu",
    marker="binaries/linux64/libftq_namespace.so",
    request="FTQ_FMU_OWN_INTERPRETER",
    query="ftq_fmu_interpreter",
    enter="ftq_fmu_enter",
    leave="ftq_fmu_leave",
)
