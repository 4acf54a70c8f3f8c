//! Applications of a defocus map (paper §5): deblurring and blur detection. (Stub.)
