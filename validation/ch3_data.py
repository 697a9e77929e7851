"""Shared Chapter-3 data for validation/test_ch3_*.py: computed once per session (lru_cache) and
stored as records of the result store under THESIS_REPRO_RESULTS (units ch3_packing and
ch3_sample of thesis_repro.studies.ch3_spectra), so the chapter scripts and the tests reuse it.

Quick scale: N = 128, phi = 0.86, 0.90, seeds 1-3, k_T/k_N = 0 (frictionless), 1e-8, 1e-4, 1e-2,
1, 2, 10, packings compressed with Phi = 1e-2 (intermediate increments to 1e-10, snapshots to
F_Th = 1e-14).  Paper scale: the thesis's N = 1024 grid (thesis_repro.studies.scales.CH3).
"""
from functools import lru_cache

from thesis_repro.studies import ch3_spectra as ch3

from thesis_repro.studies.scales import CH3_SCAN_KTS

SCAN_KTS = CH3_SCAN_KTS


@lru_cache(maxsize=None)
def params(scale="quick"):
    return ch3.parameters(scale)


@lru_cache(maxsize=None)
def samples(scale="quick"):
    """The chapter's samples (ch3_spectra.samples: the quick grid with every option, the paper
    grid in the analysis blocks of ch3_spectra.analysis_blocks)."""
    return ch3.samples(scale)[1]


@lru_cache(maxsize=None)
def small(scale="quick"):
    """The samples of the ``small`` grid (N = 128 x 5 at the paper scale, Figs 3.2, 3.9, 3.10;
    the main grid's records at the quick scale)."""
    return ch3.block_samples(scale, "small")


@lru_cache(maxsize=None)
def scan(scale="quick"):
    if scale == "paper":            # the paper scale's rigidity block holds the scan
        return samples(scale)
    P = params(scale)
    return ch3.run(P["n"], P["phis"], SCAN_KTS, P["seeds"], increment=P["increment"],
                   tol_intermediate=P["tol_intermediate"], spectra=False, rigidity=True,
                   expansions=False)


@lru_cache(maxsize=None)
def packings(scale="quick"):
    P = params(scale)
    return ch3.prepare_packings(P["n"], P["phis"], P["seeds"], increment=P["increment"],
                                tol_intermediate=P["tol_intermediate"])


def jammed_phis(S, P, kts=None):
    """The phi of the grid at which every sample's record is jammed and has its rigidities.

    The rigidity claims compare samples at one phi; a packing that is not jammed has no G
    (ch3_spectra.analyse records ``jammed = False``).  At the quick scale (phi 0.86, 0.90) every
    phi qualifies; at the paper scale the N = 1024 paths are not all jammed at phi 0.83-0.84.
    ``kts`` restricts the check to the k_T/k_N a claim reads."""
    out = []
    for phi in P["phis"]:
        recs = [r for (ph, kt, _), r in S.items() if ch3._same(ph, phi)
                and (kts is None or any(ch3._same(kt, k) for k in kts))]
        if recs and all(bool(r.get("jammed", True)) and "rigidity_error" not in r
                        for r in recs):
            out.append(phi)
    return tuple(out)
