"""Signal processing on arrays only: smoothing, resampling, information extraction, DTW."""
