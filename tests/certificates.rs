//! Every committed certificate is VALID in the independent checker (issue 3).
