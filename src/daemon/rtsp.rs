//! The RTSP server (gst-rtsp-server) behind the `rtsp` template: the live pipeline hands
//! its raw stream over through inter elements, and each client gets it as H.264 and Opus
//! from a shared media pipeline, at rtsp://HOST:PORT/miketalk.

use gstreamer::glib;
use gstreamer_rtsp_server as rtsp;
use gstreamer_rtsp_server::prelude::*;

/// The mount point clients ask for.
pub const PATH: &str = "/miketalk";

pub struct Server {
    main_loop: glib::MainLoop,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Server {
    /// Serves the stream of a `width`×`height` face at `fps` on `host:port`.
    pub fn start(
        host: &str,
        port: u16,
        width: u32,
        height: u32,
        fps: u32,
    ) -> Result<Server, String> {
        gstreamer::init().map_err(|e| e.to_string())?;
        let context = glib::MainContext::new();
        let server = rtsp::RTSPServer::new();
        server.set_address(host);
        server.set_service(&port.to_string());
        let factory = rtsp::RTSPMediaFactory::new();
        factory.set_launch(&format!(
            "( intervideosrc channel=miketalk ! video/x-raw,format=I420,width={width},height={height},framerate={fps}/1 \
             ! videoconvert ! x264enc speed-preset=ultrafast tune=zerolatency key-int-max={fps} ! rtph264pay name=pay0 pt=96 config-interval=1 \
             interaudiosrc channel=miketalk ! audio/x-raw,format=S16LE,rate=48000,channels=1 ! audioconvert ! opusenc ! rtpopuspay name=pay1 pt=97 )"
        ));
        factory.set_shared(true);
        server
            .mount_points()
            .ok_or("the RTSP server has no mount points")?
            .add_factory(PATH, factory);
        let id = server
            .attach(Some(&context))
            .map_err(|e| format!("can't serve RTSP on {host}:{port}: {e}"))?;
        let main_loop = glib::MainLoop::new(Some(&context), false);
        let running = main_loop.clone();
        let thread = std::thread::Builder::new()
            .name("rtsp".into())
            .spawn(move || {
                let _server = server;
                let _id = id;
                running.run();
            })
            .map_err(|e| e.to_string())?;
        Ok(Server {
            main_loop,
            thread: Some(thread),
        })
    }
}

impl Drop for Server {
    fn drop(&mut self) {
        self.main_loop.quit();
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}
