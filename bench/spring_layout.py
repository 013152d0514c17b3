"""The Jacobi spring pass's data layout. Its CSR rows are read one thread a vertex, so at each
step of the loop a warp's 32 threads load entry k of 32 different rows: 32 scattered words where
a slot-major layout would load one 128-byte line (the sparse-matrix world's CSR-scalar against
ELL / SELL-C). Four versions of the same arithmetic (bench.spring_variants' plain pass: no
volume step, Body or tile prologue), each as a CUDA graph of REPS launches, alternating round by
round:

- `csr`: spring_offsets / spring_other / spring_index by row (the solver's layout on the CPU and
  up to sim.JACOBI_SPLIT_MAX_VERTICES), the rest length, Jacobi scale and multiplier gathered by
  spring (spring_variants.plain_pass);
- `sliced`: SELL-32: each run of 32 vertices is a slice, padded to its longest row, entry k of
  lane l at slice_offset + 32 k + l (other and spring coalesced; the rest gathered as in csr):
  the solver's layout on a GPU above that since session 28 (mesh.spring_rows, sim.sliced_springs);
- `sliced_entries`: sliced, with each entry's rest length and scale stored in it (copies at both
  ends of a spring): only the multiplier and the neighbour's position and mass are gathered;
- `sliced_all`: sliced_entries with the multiplier in the entry too (each end keeps and writes its
  own copy; both ends compute the same dlambda from the same numbers, so the copies stay equal):
  only the neighbour's position and mass are gathered.

Every version adds a vertex's springs in its row order, so all four give the same positions and
multipliers bit for bit (checked each run). Memory a vertex at ~12 entries: sliced adds the
padding (~10-20% of entries on a sphere), sliced_entries +8 B an entry, sliced_all +16 B.

    python -m bench.spring_layout [--device cuda] [--meshes icosphere:4,sphere:100000,sphere:1000000] [--rounds 8]
"""
from __future__ import annotations

import numpy as np
import warp as wp

from .common import csr_springs, log, make_sim
from .scenes import timing_cfg
from .spring_variants import alternating_medians, plain_pass, plain_spring, variant_bench_main

wp.set_module_options({"enable_backward": False})

SLICE = wp.constant(32)  # rows a slice: a warp
REPS = 20
MESHES = "icosphere:4,sphere:100000,sphere:1000000"
VARIANTS = ("csr", "sliced", "sliced_entries", "sliced_all")
ALPHA_T = 1e-9  # compliance / h^2 (spring_variants' value)


def sliced_layout(offsets: np.ndarray, width: int = 32):
    """SELL-`width` of a CSR pattern (written before the solver's mesh.spring_rows, which the test
    checks it against): (slice_offsets, degree, pos) where entry e of row i (its k-th)
    goes to pos[e] = slice_offsets[i // width] + width k + i % width, a slice padded to its longest
    row (padding entries are never read: a row stops at its degree)."""
    n = len(offsets) - 1
    degree = np.diff(offsets).astype(np.int32)
    slices = (n + width - 1) // width
    padded = np.zeros(slices * width, dtype=np.int64)
    padded[:n] = degree
    slice_width = padded.reshape(slices, width).max(axis=1)
    slice_offsets = np.concatenate([[0], np.cumsum(slice_width * width)]).astype(np.int32)
    row = np.repeat(np.arange(n), degree)
    k = np.arange(offsets[-1]) - offsets[row]
    pos = slice_offsets[row // width] + width * k + row % width
    return slice_offsets, degree, pos


def sliced_pass_kernel(rest_in_entry: bool, lam_in_entry: bool):
    """The plain pass over SELL slices; the rest length and scale indexed by entry (`rest_in_entry`:
    their copies in each entry) or by spring, the multiplier likewise (`lam_in_entry`: each end
    keeps and writes its own copy; by spring, the lower-numbered end writes it). Where everything is
    in the entry, the spring's index is not loaded."""

    @wp.kernel(module="unique")
    def kernel(inv_mass: wp.array(dtype=float), slice_offsets: wp.array(dtype=int), degree: wp.array(dtype=int),
               other: wp.array(dtype=int), index: wp.array(dtype=int), rest_length: wp.array(dtype=float),
               scale: wp.array(dtype=float), alpha_t: float, p_in: wp.array(dtype=wp.vec3),
               lam_in: wp.array(dtype=float), p_out: wp.array(dtype=wp.vec3), lam_out: wp.array(dtype=float)):
        i = wp.tid()
        c = i // SLICE
        base = slice_offsets[c] + i - c * SLICE
        p_i = p_in[i]
        w_i = inv_mass[i]
        acc = wp.vec3(0.0)
        for k in range(degree[i]):
            e = base + k * SLICE
            j = other[e]
            s = int(0)
            if wp.static(not (rest_in_entry and lam_in_entry)):
                s = index[e]
            r = s
            if wp.static(rest_in_entry):
                r = e
            m = s
            if wp.static(lam_in_entry):
                m = e
            lam = lam_in[m]
            dlam, g = plain_spring(p_i, w_i, p_in[j], inv_mass[j], rest_length[r], scale[r], lam, alpha_t)
            acc += g
            if wp.static(lam_in_entry):
                lam_out[e] = lam + dlam  # this end's copy
            elif i < j:
                lam_out[s] = lam + dlam
        p_out[i] = p_i + acc

    return kernel


sliced_pass = sliced_pass_kernel(rest_in_entry=False, lam_in_entry=False)
sliced_entries_pass = sliced_pass_kernel(rest_in_entry=True, lam_in_entry=False)
sliced_all_pass = sliced_pass_kernel(rest_in_entry=True, lam_in_entry=True)


def measure(mesh: str, device: str, rounds: int) -> dict:
    sim = make_sim(timing_cfg(mesh, "jacobi", "geodesic", device))
    sim.step()
    topo, n = sim.topology, sim.n_vertices
    csr_off, csr_other, csr_index = csr_springs(sim)  # (the sim's own may be sliced)
    slice_offsets, degree, pos = sliced_layout(topo.spring_offsets)
    total = int(slice_offsets[-1])

    def entry_array(values, dtype, fill=0):
        a = np.full(total, fill, dtype=values.dtype)
        a[pos] = values
        return wp.array(a, dtype=dtype, device=device)

    rest, scale = sim.d_rest_length.numpy(), sim.d_jacobi_scale.numpy()
    lam0 = np.random.default_rng(3).normal(scale=1e-6, size=len(rest)).astype(np.float32)  # multipliers in play
    d_slices = wp.array(slice_offsets, dtype=int, device=device)
    d_degree = wp.array(degree, dtype=int, device=device)
    s_other = entry_array(topo.spring_other.astype(np.int32), int)
    s_index = entry_array(topo.spring_index.astype(np.int32), int)
    s_rest = entry_array(rest[topo.spring_index], float)
    s_scale = entry_array(scale[topo.spring_index], float)
    s_lam_in = entry_array(lam0[topo.spring_index], float)
    p_in = wp.clone(sim.x)
    lam_in = wp.array(lam0, dtype=float, device=device)
    outs = {k: (wp.zeros_like(p_in), wp.array(lam0, dtype=float, device=device)) for k in VARIANTS}
    outs["sliced_all"] = (outs["sliced_all"][0], wp.zeros(total, dtype=float, device=device))
    m = sim.d_inv_mass
    args = {"csr": (plain_pass, [m, csr_off, csr_other, csr_index, sim.d_rest_length,
                                 sim.d_jacobi_scale, ALPHA_T, p_in, lam_in]),
            "sliced": (sliced_pass, [m, d_slices, d_degree, s_other, s_index, sim.d_rest_length, sim.d_jacobi_scale,
                                     ALPHA_T, p_in, lam_in]),
            "sliced_entries": (sliced_entries_pass, [m, d_slices, d_degree, s_other, s_index, s_rest, s_scale,
                                                     ALPHA_T, p_in, lam_in]),
            "sliced_all": (sliced_all_pass, [m, d_slices, d_degree, s_other, s_index, s_rest, s_scale, ALPHA_T, p_in,
                                             s_lam_in])}
    fns = {k: (lambda k=k: wp.launch(args[k][0], n, inputs=args[k][1], outputs=list(outs[k]), device=device))
           for k in VARIANTS}
    for f in fns.values():
        f()
    wp.synchronize_device(device)
    p_ref, lam_ref = outs["csr"][0].numpy(), outs["csr"][1].numpy()
    same = {k: bool(np.array_equal(outs[k][0].numpy(), p_ref)) for k in VARIANTS[1:]}
    for k in ("sliced", "sliced_entries"):
        same[k] = same[k] and bool(np.array_equal(outs[k][1].numpy(), lam_ref))
    # sliced_all: each entry's copy is its spring's new multiplier (both ends, so both copies equal)
    copies = outs["sliced_all"][1].numpy()[pos]
    same["sliced_all"] = same["sliced_all"] and bool(np.array_equal(copies, lam_ref[topo.spring_index]))
    ms = alternating_medians(fns, device, rounds, REPS)
    row = {"mesh": mesh, "n_vertices": n, "rounds": rounds, "entries": len(topo.spring_other),
           "padding": (total - len(topo.spring_other)) / len(topo.spring_other)}
    row |= {f"ms_{k}": v for k, v in ms.items()}
    row |= {f"{k}_over_csr": ms[k] / ms["csr"] for k in VARIANTS[1:]}
    row |= {f"{k}_bits_of_csr": v for k, v in same.items()}
    log(f"{mesh} ({n} vertices, padding {row['padding']:.1%}): ms a pass " + ", ".join(f"{k} {v:.4f}" for k, v in
                                                                                       ms.items())
        + "; the bits of csr: " + ", ".join(f"{k} {v}" for k, v in same.items()))
    return row


def main(argv=None) -> int:
    return variant_bench_main("spring_layout", __doc__, MESHES, measure,
                              ["mesh", "n_vertices", "padding", "ms_csr", "ms_sliced", "ms_sliced_entries",
                               "ms_sliced_all", "sliced_over_csr", "sliced_entries_over_csr", "sliced_all_over_csr"],
                              "the Jacobi spring pass by layout, ms (median of rounds)", argv)


if __name__ == "__main__":
    raise SystemExit(main())
