"""The web console (docs/web-console.md): `console.WebConsole` on the service's HTTP server,
`security` (token, Host and cross-site checks), `overlay` (the camera view), `qr`."""
