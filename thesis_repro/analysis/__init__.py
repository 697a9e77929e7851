"""What is measured on one force-balanced state: contact geometry, Jacobian and Hessian, eigenmodes and spectra, rigidity, rattlers."""
