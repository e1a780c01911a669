"""Plugin ilc, layer 5: iterative learning control of the swing-up (Jung & Wen 2003, Section 2 and Appendix A).

- :mod:`ilc.basis`: the input's basis functions (Laguerre, Fourier), ``u = Ψ λ``;
- :mod:`ilc.openloop`: the open-loop swing-up on the model, Newton-Raphson on λ;
- :mod:`ilc.learning`: its refinement on the plant from measured end-point errors,
  saved after every trial and resumable;
- :mod:`ilc.policy`: playback of the learned input, with the hand-over to the balancer;
  ``make_policy("ilc", env)`` learns on the env first;
- :mod:`ilc.cli`: the options and action of ``rip-gym learn``.

Quick start::

    from ilc import learn
    run = learn(path="results/ilc/learned.json")      # solve, then trials until capture
    run.captured_at, [t.error_norm for t in run.trials]
"""

from ilc.basis import BASES, Basis, FourierBasis, LaguerreBasis, make_basis
from ilc.learning import LearningOptions, LearningRun, Trial, learn, load_run, save_run
from ilc.openloop import HANGING, ILCSettings, OpenLoopResult, solve_open_loop
from ilc.policy import ILCHybridPolicy, ILCPolicy, make_ilc_policy

__all__ = [
    "BASES",
    "HANGING",
    "Basis",
    "FourierBasis",
    "ILCHybridPolicy",
    "ILCPolicy",
    "ILCSettings",
    "LaguerreBasis",
    "LearningOptions",
    "LearningRun",
    "OpenLoopResult",
    "Trial",
    "learn",
    "load_run",
    "make_basis",
    "make_ilc_policy",
    "save_run",
    "solve_open_loop",
]
