"""Plugin ilc, layer 5: iterative learning control of the swing-up (Jung & Wen 2003, Section 2).

- [`ilc.basis`][]: the input's basis functions (Laguerre, Fourier), ``u = Ψ λ``;
- [`ilc.openloop`][]: the open-loop swing-up on the model, Newton-Raphson on λ;
- [`ilc.trials`][]: trials on the plant and what they measure;
- [`ilc.update`][]: the update from a trial, the model linearized along it;
- [`ilc.runfile`][]: the record of a learning run and its JSON file;
- [`ilc.learning`][]: the learning loop, saved after every trial and resumable;
- [`ilc.playback`][]: playback of the learned input, with the hand-over to the balancer;
- [`ilc.policy`][]: the registry's ``"ilc"`` (``make_policy("ilc", env)``), which
  learns on the env first;
- [`ilc.cli`][]: the options and action of ``rip-gym learn``.

Quick start:

    from ilc import learn
    run = learn(path="results/ilc/learned.json")      # solve, then trials until capture
    run.captured_at, [t.error_norm for t in run.trials]
"""

from ilc.basis import BASES, Basis, ContinuousLaguerreBasis, FourierBasis, LaguerreBasis, make_basis
from ilc.learning import learn
from ilc.openloop import HANGING, ILCSettings, OpenLoopResult, solve_open_loop
from ilc.playback import ILCHybridPolicy, ILCPolicy
from ilc.policy import make_ilc_policy
from ilc.runfile import LearningOptions, LearningRun, Trial, load_run, save_run

__all__ = [
    "BASES",
    "HANGING",
    "Basis",
    "ContinuousLaguerreBasis",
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
