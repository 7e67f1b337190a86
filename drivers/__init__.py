"""Device drivers behind one small interface (see drivers.base), chosen by URL."""
