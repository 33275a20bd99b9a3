"""``sot2-drake bench``: how fast the controllers are, measured side by side in one run.

Five parts, each timed with interleaved repetitions (machines are shared and noisy: every case
of a part is run in short blocks, round-robin in a shuffled order, so slow phases of the
machine hit all cases alike, and ratios are taken between cases of the same run):

1. **Controller updates** (median and p99, µs): the SMC, the T2 and the T1 compensator, on the
   paper's 3-DOF arm and a 7-DOF chain, with 1, 10 and 50 active rules, and the SMC and the
   default-preset T2 of the real 7-DOF Panda (``panda_7dof``: ``diagrams/robots/panda.yaml``,
   its own model, its P resolved from ``smc.feedback_bandwidth``; skipped with a note without
   example-robot-data), along two paths:

   * ``simulator``: the periodic discrete update as Drake dispatches it. The system sits in a
     small Diagram with its inputs fed by ``ConstantVectorSource`` s; each repetition sets the
     root context's time (which invalidates the cached update) and calls
     ``Diagram.EvalUniquePeriodicDiscreteUpdate``, which runs the same event dispatch as the
     Simulator (Diagram → LeafSystem → the Python callback, its input-port ``Eval`` s through the
     diagram and its ``DiscreteValues`` writes). The update is computed, not applied, so the
     context, and with it the rule bank, is the same at every repetition.
   * ``core``: the cycle alone on arrays, ``evolving_step_packed`` on the packed bank (the
     SMC's law for the SMC). ``t1``/``t2`` run scenario 5.2's ``preset: paper`` (the one
     self-evolving cycle with the paper's options: growth and pruning on the index, learning
     from e, constant consequents) on the compiled kernel (``kernel: auto``); ``t2_numpy`` is
     the same T2 network on the NumPy reference path (``kernel: numpy``), measured in the same
     run: the before/after of the kernel.
   * ``period``: the compensator's compiled period alone
     (``FuzzyCompensator.period_call``: the inputs, the checks, one cycle, on the memory the
     context holds); simulator − period is Drake's dispatch and the adapter around it.

   Banks hold exactly K active rules (filled directly: centres near the input, widths near
   θ_M, random consequents, ``cycle`` = 5000; ``params.new_bank()`` set into the compensator
   with ``set_rule_bank``) in a capacity R = max(K, the scenario's ``max_rules``). The
   growth/pruning thresholds are set to α1 = k_d/2 and α2 = (1 + k_d)/2 around the index k_d of
   that bank and input, so no timed update changes the structure; this is checked after timing
   (``change == 0`` and ``num_rules == K``, every path).
   A breakdown of the 3-DOF, 10-rule T2 update (its input ports' ``Eval``, the compiled period
   alone, the rest: Drake's dispatch and the adapter) and of the 3-DOF Python SMC update says
   where the time goes. Every timed call is public: no private attribute of a system is read
   and nothing is patched.
2. **Closed loop** of scenario 5.2 (``diagrams/paper_5_2_jitter_interference.yaml``): the
   real-time factor of ``smc``, ``t2`` and ``idc`` over rounds of (smc, t2, idc) (the order
   rotates each round; medians reported) and t2's wall time over idc's per round. One more t2
   run is stepped one control period at a time: each whole period (``Simulator.AdvanceTo``)
   and, before it, the compensator's and the SMC's update evaluated at the state the period's
   own update sees (``EvalUniquePeriodicDiscreteUpdate`` on the live context), wall and
   thread-CPU time: the longest, against the paper's 2 ms, with the garbage collections that
   fell inside it. ``idc`` (Drake's InverseDynamicsController, no Python system in its
   diagram) is the floor every row is divided by.
3. **IT2 inference against pyit2fls** (optional: ``pip install 'sot2-drake[bench]'``): the same
   rule base as a pyit2fls ``IT2TSK`` (``IT2FS_Gaussian_UncertStd`` memberships with standard
   deviations σ ± Δσ, product t-norm, constant consequents = our weights). pyit2fls's IT2 TSK
   type-reduces with EIASC (an exact Karnik-Mendel algorithm) and outputs (y_l + y_r)/2: our
   ``karnik_mendel`` reducer. Swapping its ``algorithm`` for its own ``NT_algorithm`` gives our
   ``nie_tan``. Our ``q_factor`` (q = 0.5: the mean of the normalised upper and lower outputs)
   has no pyit2fls counterpart; its distance from KM is shown for information only. Ours is
   ``network_output``, on the compiled kernel for all three reducers (the exact KM through
   ``core.type_reduction_kernel``; the report says which path each one took).
4. **Scaling** of the T2 update (core and simulator) with the DOF (3, 7, 12; 10 rules) and the
   number of rules (R = K = 10, 50, 200; 3 DOF), with fitted power-law exponents, as a table
   and a PNG plot.
5. **The closed loop's floor** (``bench/floor.py``): µs per 1 ms period of the paper arm's
   plant alone, beside unconnected and chained Drake systems (flat and nested: what a system
   costs a loop by existing), and of scenario 5.2 with idc, smc and t2 with and without its
   disturbances and the divergence monitor.

Speed is measured here, never in tests; ``--quick`` is a smoke run whose numbers are only
indicative.
"""
