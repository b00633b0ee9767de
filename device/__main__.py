from device.cli.main import entry

if __name__ == "__main__":  # not when a child process (the renderer's) imports it
    entry()
