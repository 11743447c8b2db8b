"""One exception root for dqverify.

Bad input (``...Error`` subclasses that also derive from :class:`ValueError`)
is kept apart from "no solution" outcomes, which are results, not exceptions.
"""

__all__ = [
    "DQVerifyError",
    "InvalidSpec",
    "ExpressionError",
    "FormulaError",
    "UnsupportedFormula",
    "AutomatonError",
    "KernelError",
    "EnclosureError",
    "InvalidQuantizer",
    "InvalidRegion",
    "ResourceLimit",
    "SoundnessAlarm",
]


class DQVerifyError(Exception):
    """Root of every exception raised by dqverify. ``file`` names the file an error is about
    (None when it is about none)."""

    file = None


class InvalidSpec(DQVerifyError, ValueError):
    """A specification file (or the equivalent Python input) is malformed.

    ``file`` and ``key`` name where the problem is; the message says what was
    expected.
    """

    def __init__(self, message, *, file=None, key=None):
        self.file = file
        self.key = key
        where = ""
        if file is not None:
            where += f"{file}: "
        if key is not None:
            where += f"[{key}] "
        super().__init__(where + message)


class ExpressionError(DQVerifyError, ValueError):
    """An expression of the safe expression language could not be parsed."""

    def __init__(self, message, *, text=None, column=None):
        self.text = text
        self.column = column
        if text is not None and column is not None:
            # a window of the text around the column (texts may be long), one line
            a = max(0, column - 1 - 40)
            shown = text[a:column - 1 + 40].replace("\n", " ").replace("\t", " ")
            pre, post = ("..." if a > 0 else ""), ("..." if column - 1 + 40 < len(text) else "")
            message = (f"{message} (column {column})\n  {pre}{shown}{post}\n  "
                       f"{' ' * (len(pre) + column - 1 - a)}^")
        super().__init__(message)


class FormulaError(ExpressionError):
    """A temporal formula could not be parsed or names an unknown set."""


class UnsupportedFormula(DQVerifyError, ValueError):
    """The formula parses but lies outside the fragments dqverify solves."""


class AutomatonError(InvalidSpec):
    """An automaton file (HOA) is malformed, not deterministic, or too large."""


class KernelError(DQVerifyError, RuntimeError):
    """A casadi expression could not be compiled into a batch kernel."""


class EnclosureError(DQVerifyError, ArithmeticError):
    """A sound enclosure (interval bound, a priori enclosure) could not be found."""


class InvalidQuantizer(DQVerifyError, ValueError):
    """A quantizer violates its parameters or conditions (i)-(iii) of Section IV-A."""


class InvalidRegion(DQVerifyError, ValueError):
    """A region or a sequence of regions violates the choosing rules of Section IV-B."""


class ResourceLimit(InvalidSpec):
    """The problem would exceed a resource bound (memory, sizes, step counts).

    Raised *before* the work starts, with the estimate and the limit in the message
    (e.g. "needs about 9.3 TB for 10^12 cells x 2 inputs; limit 19 GB (--max-memory)").
    """


class SoundnessAlarm(DQVerifyError):
    """An independent check refutes a claim the verdict would rest on (e.g. a user's growth
    bound that sampled trajectories leave): the run stops with exit 3 and the counterexample
    in the message, naming the file, the key and the check."""

    def __init__(self, message, *, file=None, key=None, check=None):
        self.file, self.key, self.check = file, key, check
        where = ""
        if file is not None:
            where += f"{file}: "
        if key is not None:
            where += f"[{key}] "
        super().__init__(where + (f"{check}: " if check else "") + message)
