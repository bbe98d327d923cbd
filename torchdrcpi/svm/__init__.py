"""Kernel C-SVMs in torch: kernels, the batched dual solver, classifiers."""
