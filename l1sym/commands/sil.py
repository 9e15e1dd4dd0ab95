"""The ``--sil`` option of ``simulate`` and ``sweep``: the generated C to step in the loop (apart from
:mod:`l1sym.commands.common`, so that the commands without it do not import the code generator)."""

from __future__ import annotations

from ..codegen.sil import SILStep
from ..errors import ConfigError

__all__ = ["sil_step"]


def sil_step(args) -> SILStep | None:
    """The generated C to step (``--sil``, in ``--real``), or None; ``--real`` alone is refused."""
    if args.sil:
        return SILStep(args.real or "double")
    if args.real is not None:
        raise ConfigError("--real is the floating type of the --sil build: give --sil with it")
    return None
