//! The RTSP server (gst-rtsp-server) behind the `rtsp` template: the live pipeline hands
//! its raw stream over through inter elements, and each client gets it as H.264 and Opus
//! from a shared media pipeline, at rtsp://HOST:PORT/miketalk. A client that goes away
//! takes its sessions with it: they are removed when its connection closes, and those of
//! clients that vanish without closing expire and are swept.

use gstreamer::glib;
use gstreamer_rtsp_server as rtsp;
use gstreamer_rtsp_server::prelude::*;

/// The mount point clients ask for.
pub const PATH: &str = "/miketalk";

/// How often expired sessions (of clients gone without a word) are swept.
const SWEEP_SECONDS: u64 = 5;

/// Removes a client's sessions from the pool when its connection closes: without it a
/// killed client's session, with its share of the media's transports and buffers, stays
/// until it expires, and gst-rtsp-server frees an expired one only when swept.
fn release_sessions_of_closed_clients(server: &rtsp::RTSPServer) {
    server.connect_client_connected(|server, client| {
        let sessions = std::sync::Arc::new(std::sync::Mutex::new(Vec::<String>::new()));
        {
            let sessions = std::sync::Arc::clone(&sessions);
            client.connect_new_session(move |_, session| {
                if let (Some(id), Ok(mut s)) = (session.sessionid(), sessions.lock()) {
                    s.push(id.to_string());
                }
            });
        }
        let pool = server.session_pool();
        client.connect_closed(move |_| {
            let (Some(pool), Ok(ids)) = (pool.as_ref(), sessions.lock()) else {
                return;
            };
            for id in ids.iter() {
                if let Some(session) = pool.find(id) {
                    let _ = pool.remove(&session);
                }
            }
            tracing::debug!("an RTSP client left; {} sessions remain", pool.n_sessions());
        });
    });
}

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
             ! videoconvert ! x264enc speed-preset=ultrafast tune=zerolatency key-int-max={fps} ! video/x-h264,profile=constrained-baseline ! rtph264pay name=pay0 pt=96 config-interval=1 \
             interaudiosrc channel=miketalk ! audio/x-raw,format=S16LE,rate=48000,channels=1 ! audioconvert ! opusenc ! rtpopuspay name=pay1 pt=97 )"
        ));
        factory.set_shared(true);
        // One media for the server's life, kept playing between audiences: stopping it
        // when the last client left and starting it for the next leaked ~2 MB each time
        // (gst-rtsp-server 1.22). A second prepare holds it; clients come and go.
        factory.connect_media_configure(|_, media| {
            let held = std::sync::atomic::AtomicBool::new(false);
            media.connect_prepared(move |media| {
                if !held.swap(true, std::sync::atomic::Ordering::SeqCst) {
                    let _ = media.prepare(None);
                }
            });
        });
        server
            .mount_points()
            .ok_or("the RTSP server has no mount points")?
            .add_factory(PATH, factory);
        release_sessions_of_closed_clients(&server);
        let pool = server
            .session_pool()
            .ok_or("the RTSP server has no session pool")?;
        let sweep = glib::timeout_source_new(
            std::time::Duration::from_secs(SWEEP_SECONDS),
            None,
            glib::Priority::DEFAULT,
            move || {
                pool.cleanup();
                glib::ControlFlow::Continue
            },
        );
        sweep.attach(Some(&context));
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
