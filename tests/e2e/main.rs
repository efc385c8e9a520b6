//! End-to-end tests that start real `dmvslam` processes.
