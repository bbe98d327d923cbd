"""Kernel C-SVMs in torch: kernels, a batched dual solver, binary and one-vs-rest classifiers."""

from torchdrcpi.svm import kernels
from torchdrcpi.svm.classifier import KernelSVC, OneVsRestSVC
from torchdrcpi.svm.kernels import KernelSpec, kernel, polynomial_kernel, rbf_kernel
from torchdrcpi.svm.solver import (
    ConvergenceWarning,
    DualSolution,
    KernelOverflowError,
    solve_dual,
)

__all__ = [
    "ConvergenceWarning",
    "DualSolution",
    "KernelOverflowError",
    "KernelSVC",
    "KernelSpec",
    "OneVsRestSVC",
    "kernel",
    "kernels",
    "polynomial_kernel",
    "rbf_kernel",
    "solve_dual",
]
