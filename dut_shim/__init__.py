"""dut_shim package."""
