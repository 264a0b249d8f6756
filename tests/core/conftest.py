"""Shared statistics for the replay tests (scipy is not in the env)."""
import numpy as np
import pytest

# A correct sampler fails one chi-square test with probability 0.001.
SIGNIFICANCE = 1e-3


def chi2_pvalue(counts, probs) -> float:
    """Pearson chi-square goodness-of-fit p-value, df = (#cells with p > 0) - 1.

    P(X > s) for X ~ chi2(df) is the regularised upper incomplete gamma Q(df/2, s/2),
    which torch provides. Asserts that no zero-probability cell was sampled.
    """
    import torch
    torch.set_num_threads(1)
    counts = np.asarray(counts, dtype=np.float64)
    probs = np.asarray(probs, dtype=np.float64)
    assert counts[probs == 0].sum() == 0, 'a zero-probability cell was sampled'
    cells = probs > 0
    expected = counts.sum() * probs[cells]
    stat = float(((counts[cells] - expected) ** 2 / expected).sum())
    df = int(cells.sum()) - 1
    return float(torch.special.gammaincc(torch.tensor(df / 2.0, dtype=torch.float64),
                                         torch.tensor(stat / 2.0, dtype=torch.float64)))


@pytest.fixture
def chi2_test():
    """chi2_test(counts, probs) asserts the fit at SIGNIFICANCE and returns the p-value."""
    def check(counts, probs):
        p = chi2_pvalue(counts, probs)
        assert p > SIGNIFICANCE, f'chi-square p-value {p:.2e} <= {SIGNIFICANCE}'
        return p
    return check


@pytest.fixture
def chi2_pvalue_fn():
    return chi2_pvalue
