"""Human codes: coding schemes, coders' tracks and agreement between coders."""
