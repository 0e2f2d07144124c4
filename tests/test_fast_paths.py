"""The evaluation's shortcuts (for speed) compute the same numbers as the plain formulas they replace."""

from __future__ import annotations

import os
import platform
import subprocess
import sys

import numpy as np
import torch
from test_rl_toys import toy_setup

from akgvp.envs.vec import VecObjectNav
from akgvp.graph.adapt import GraphAdaptation, eq4_formula
from akgvp.policy import create_navigator
from akgvp.rl.a3c import pull_weights, push_grads

torch.set_num_threads(1)


def test_adaptation_without_autograd_equals_the_eq4_formula_bitwise():
    g = torch.Generator().manual_seed(0)
    nodes, observed = torch.randn(6, 5, 8, generator=g), torch.randn(6, 8, generator=g)
    zone, update = torch.tensor([0, 4, 2, 2, 1, 3]), torch.tensor([True, False, True, True, False, True])
    adapt = GraphAdaptation(0.37)
    formula = eq4_formula(adapt.lam, nodes, zone, observed, update).detach()  # the one-hot eq.-4 expression
    with torch.no_grad():
        fast = adapt(nodes, zone, observed, update)
    assert torch.equal(fast, formula)
    assert not torch.equal(fast, nodes)  # the updated rows did move
    assert torch.equal(fast[1], nodes[1]) and torch.equal(fast[4], nodes[4])


def test_adaptation_with_autograd_gives_the_eq4_formulas_values_and_gradients():
    """Training's path (the moved nodes only, hand-written backward) against autograd through
    the one-hot formula: values and node / observation gradients bitwise, lambda's gradient up
    to the order of its float sum. Two chained steps, so the gradient also crosses a step."""
    g = torch.Generator().manual_seed(0)
    nodes0, observed = torch.randn(6, 5, 8, generator=g), torch.randn(2, 6, 8, generator=g)
    zones = torch.tensor([[0, 4, 2, 2, 1, 3], [1, 1, 0, 2, 4, 3]])
    updates = torch.tensor([[True, False, True, True, False, True], [False, True, True, False, False, True]])
    weight = torch.randn(6, 5, 8, generator=g)
    results = []
    for fast in (False, True):
        adapt = GraphAdaptation(0.37)
        nodes, obs = nodes0.clone().requires_grad_(True), observed.clone().requires_grad_(True)
        x = nodes
        for t in range(2):
            x = adapt(x, zones[t], obs[t], updates[t]) if fast else eq4_formula(adapt.lam, x, zones[t], obs[t], updates[t])
        (x * weight).sum().backward()
        results.append((x.detach(), nodes.grad, obs.grad, adapt.lam.grad))
    (v0, gn0, go0, gl0), (v1, gn1, go1, gl1) = results
    assert torch.equal(v1, v0) and torch.equal(gn1, gn0) and torch.equal(go1, go0)
    torch.testing.assert_close(gl1, gl0, rtol=1e-6, atol=1e-6)
    assert float(gl0.abs()) > 0 and not torch.equal(gn0, weight)  # lambda and the moved nodes do get gradient


def test_pull_weights_and_push_grads_do_what_load_state_dict_and_a_grad_copy_do():
    _, builder, graphs = toy_setup()
    torch.manual_seed(0)
    shared = create_navigator("akgvp-base", builder.dims, {}, graphs=graphs)
    torch.manual_seed(1)
    local = create_navigator("akgvp-base", builder.dims, {}, graphs=graphs)
    assert not all(torch.equal(a, b) for a, b in zip(local.state_dict().values(), shared.state_dict().values(), strict=True))
    pull_weights(local, shared)
    assert all(torch.equal(a, b) for a, b in zip(local.state_dict().values(), shared.state_dict().values(), strict=True))
    for p in local.parameters():
        p.grad = torch.randn_like(p)
    push_grads(local, shared)
    assert all(torch.equal(s.grad, p.grad) for s, p in zip(shared.parameters(), local.parameters(), strict=True))


def test_reset_of_some_rows_equals_the_full_batch_initial_state():
    world, builder, graphs = toy_setup()
    torch.manual_seed(0)
    nav = create_navigator("akgvp-base", builder.dims, {}, graphs=graphs).eval()
    env = VecObjectNav(world, 6, seed=1)
    obs = builder(env.reset())
    with torch.no_grad():
        state = nav(obs, None).state
        for _ in range(3):  # move the state away from the initial one
            state = nav(builder(env.step(np.full(6, 2))[0]), state).state
        obs = builder(env.step(np.array([5, 0, 5, 1, 0, 0]))[0])  # Done ends rows 0 and 2
        assert obs.episode_start.tolist() == [True, False, True, False, False, False]
        m = obs.episode_start
        fresh = nav.initial_state(obs)
        want = {k: torch.where(m.view(-1, *([1] * (v.dim() - 1))), fresh[k], v) for k, v in state.items()}
        got = nav._reset_rows(obs, state)
    assert got.keys() == want.keys()
    assert all(torch.equal(got[k], want[k]) and got[k].dtype == want[k].dtype for k in want)
    assert not torch.equal(got["hl.nodes"], state["hl.nodes"])


def test_conv1x1_as_a_matmul_on_small_maps_equals_the_conv_and_its_gradients():
    from akgvp.policy.common import MATMUL_MAX_POSITIONS, conv1x1

    torch.manual_seed(0)
    conv = torch.nn.Conv2d(12, 5, 1)
    for side in (1, 2, 3):
        x = torch.randn(4, 12, side, side, requires_grad=True)
        fast = conv1x1(conv, x)
        assert (side * side <= MATMUL_MAX_POSITIONS) == (fast.stride() != conv(x).stride())  # matmul only on small maps
        g = torch.randn_like(fast)
        grads = torch.autograd.grad(fast, (x, conv.weight, conv.bias), g)
        want = torch.autograd.grad(conv(x), (x, conv.weight, conv.bias), g)
        torch.testing.assert_close(fast, conv(x), rtol=1e-5, atol=1e-6)
        for a, b in zip(grads, want, strict=True):
            torch.testing.assert_close(a, b, rtol=1e-5, atol=1e-6)


def test_importing_akgvp_makes_openmp_threads_wait_passively_unless_told_otherwise():
    code = "import akgvp, os; print(os.environ['OMP_WAIT_POLICY'])"
    env = {k: v for k, v in os.environ.items() if k != "OMP_WAIT_POLICY"}
    run = lambda e: subprocess.run([sys.executable, "-c", code], env=e, capture_output=True, text=True, check=True).stdout.strip()  # noqa: E731
    assert run(env) == "PASSIVE"
    assert run({**env, "OMP_WAIT_POLICY": "ACTIVE"}) == "ACTIVE"


#: Prints whether akgvp tuned malloc and how many MiB of a new 24 MiB tensor glibc mmaps (an
#: mmapped block goes back to the OS when freed and is faulted in again by the next update).
MMAPPED = """
import ctypes, akgvp, torch
class MallInfo2(ctypes.Structure):
    _fields_ = [(n, ctypes.c_size_t) for n in ("arena", "ordblks", "smblks", "hblks", "hblkhd", "usmblks", "fsmblks", "uordblks", "fordblks", "keepcost")]
libc = ctypes.CDLL(None)
libc.mallinfo2.restype = MallInfo2
before = libc.mallinfo2().hblkhd
x = torch.ones(6_000_000)
print(akgvp.MALLOC_TUNED, (libc.mallinfo2().hblkhd - before) >> 20)
"""


def test_importing_akgvp_keeps_big_blocks_on_the_heap_unless_the_user_set_malloc():
    if platform.libc_ver()[0] != "glibc":
        return  # glibc only
    env = {k: v for k, v in os.environ.items() if not k.startswith(("MALLOC_", "AKGVP_MALLOC"))}
    run = lambda e: subprocess.run([sys.executable, "-c", MMAPPED], env=e, capture_output=True, text=True, check=True).stdout.split()  # noqa: E731
    assert run(env) == ["True", "0"]  # reused from the heap, never returned
    tuned, mib = run({**env, "AKGVP_MALLOC": "default"})
    assert tuned == "False" and int(mib) >= 20  # glibc's default: its own mapping
    assert run({**env, "MALLOC_MMAP_THRESHOLD_": "131072", "MALLOC_TRIM_THRESHOLD_": "131072"})[0] == "False"  # the user's settings win


def test_pick_threads_takes_the_free_cpus_at_least_one():
    from akgvp.rl.layout import pick_threads

    assert pick_threads(2, 2, 0.0) == 2
    assert pick_threads(2, 2, 0.4) == 2  # a mostly idle machine
    assert pick_threads(2, 2, 1.0) == 1  # one competing process: one thread
    assert pick_threads(2, 2, 5.0) == 1
    assert pick_threads(1, 16, 0.0) == 1  # never more than asked
    assert pick_threads(16, 16, 3.0) == 13


def _fake_task(root, pid, tid, state, nice):
    d = root / str(pid) / "task" / str(tid)
    d.mkdir(parents=True)
    rest = ["0"] * 40
    rest[0], rest[16] = state, str(nice)
    (d / "stat").write_text(f"{tid} (py thon) " + " ".join(rest) + "\n")


def test_busy_cpus_counts_runnable_tasks_of_others_not_niced_above_us(tmp_path):
    from akgvp.rl.layout import busy_cpus

    mine = os.nice(0)
    _fake_task(tmp_path, 11, 11, "R", mine)        # counts
    _fake_task(tmp_path, 11, 12, "R", mine)        # a second runnable thread of it: counts
    _fake_task(tmp_path, 12, 12, "S", mine)        # sleeping
    _fake_task(tmp_path, 13, 13, "R", mine + 5)    # niced background job
    _fake_task(tmp_path, os.getpid(), os.getpid(), "R", mine)  # this process
    assert busy_cpus(samples=2, interval=0.0, proc=tmp_path) == 2.0


def test_evaluation_rows_do_not_depend_on_the_thread_count():
    from akgvp.envs.episodes import sample_episodes
    from akgvp.kernels import torch_threads
    from akgvp.rl.config import EvalConfig
    from akgvp.rl.evaluate import run_episodes

    world, builder, graphs = toy_setup()
    torch.manual_seed(0)
    nav = create_navigator("akgvp-base", builder.dims, {}, graphs=graphs)
    episodes = sample_episodes(world.scenes, 24, 0, "test")
    runs = []
    for n in (1, 2):
        with torch_threads(n):
            runs.append(run_episodes(nav, world, builder, episodes, EvalConfig(max_steps=15, batch=8), seed=0)[0])
    assert runs[0] == runs[1]


def test_clip_grad_norm_is_torchs_bit_for_bit_below_at_and_above_the_limit():
    from akgvp.rl.a3c import clip_grad_norm

    g = torch.Generator().manual_seed(0)
    base = [torch.randn(30, 20, generator=g) * 0.01, torch.randn(7, generator=g) * 0.01]
    norm = float(torch.linalg.vector_norm(torch.cat([t.reshape(-1) for t in base])))
    # norm + 5e-7: under the limit, yet torch's coefficient max / (norm + 1e-6) < 1 still scales
    for limit in (norm * 10, norm + 5e-7, norm, norm / 10):
        ours, ref = ([torch.nn.Parameter(t.clone()) for t in base] for _ in range(2))
        for p, t in zip([*ours, *ref], [*base, *base], strict=True):
            p.grad = t.clone()
        clip_grad_norm(ours, limit)
        torch.nn.utils.clip_grad_norm_(ref, limit)
        assert all(torch.equal(a.grad, b.grad) for a, b in zip(ours, ref, strict=True)), limit
