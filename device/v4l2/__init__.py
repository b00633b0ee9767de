"""V4L2 capture through ioctl + mmap (see the V4L2 issue)."""
