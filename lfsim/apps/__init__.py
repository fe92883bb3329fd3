"""Applications of light field atoms beyond compressive capture (paper Sec. 7).

* :mod:`~lfsim.apps.compression` - a light field as kappa coefficients per 4D patch (Eq. 10);
* :mod:`~lfsim.apps.denoising` - sparse coding of noisy 4D patches, and a 2D per-view baseline;
* :mod:`~lfsim.apps.undappling` - a conventional photo from a mask-coded image: divide the
  mask's projection out, then clean the residual pattern with a coupled 2D dictionary.
"""
