"""Errors that the command line turns into one-line messages with exit status 2."""

_CONTROL = {c: f"\\x{c:02x}" for c in range(32)} | {0x7f: "\\x7f", 0x85: "\\x85", 0x2028: "\\u2028",
                                                     0x2029: "\\u2029"}
_CONTROL.update({ord("\n"): "\\n", ord("\r"): "\\r", ord("\t"): "\\t"})


def one_line(text: str) -> str:
    """``text`` with line breaks and other control characters escaped (a hostile file name or key
    cannot split the message or write to the terminal)."""
    return str(text).translate(_CONTROL)


class InputError(ValueError):
    """Bad user input. ``str(err)`` is the whole one-line message, naming the field."""

    def __init__(self, field: str, message: str):
        self.field = one_line(field)
        super().__init__(f"{self.field}: {one_line(message)}")


class SimulationFailed(RuntimeError):
    """A candidate that cannot be scored (LAMMPS error, lost atoms, unconverged relaxation,
    non-finite or runaway output): recorded as failed with this reason, never a crash."""
