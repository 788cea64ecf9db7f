//! The SRB plant (being written).
