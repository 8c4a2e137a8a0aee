//! How the driver reaches the device: a [`HidTransport`] carries 64-byte reports. Two
//! implementations: [`HidapiTransport`] (a real display on USB, hidapi's pure-Rust hidraw backend)
//! and [`crate::firmware::SimTransport`] (the simulated firmware).

use haptix::{Error, Result};

use crate::protocol::REPORT_LEN;

/// A bus carrying the display's numbered 64-byte reports.
pub trait HidTransport: Send {
    /// Sends an output report (byte 0 is the report id). `[servo]`
    fn write(&mut self, report: &[u8; REPORT_LEN]) -> Result<()>;

    /// Takes the newest input report, if one arrived; never blocks. `[servo]`
    fn read(&mut self, buf: &mut [u8; REPORT_LEN]) -> Result<bool>;

    /// Reads feature report `id` into `buf`. `[main]`
    fn get_feature(&mut self, id: u8, buf: &mut [u8; REPORT_LEN]) -> Result<()>;
}

/// A transport shared with someone else (a test that keeps the simulated firmware after the
/// driver is gone): each call locks it.
impl<T: HidTransport> HidTransport for std::sync::Arc<std::sync::Mutex<T>> {
    fn write(&mut self, report: &[u8; REPORT_LEN]) -> Result<()> {
        self.lock().unwrap_or_else(|e| e.into_inner()).write(report)
    }

    fn read(&mut self, buf: &mut [u8; REPORT_LEN]) -> Result<bool> {
        self.lock().unwrap_or_else(|e| e.into_inner()).read(buf)
    }

    fn get_feature(&mut self, id: u8, buf: &mut [u8; REPORT_LEN]) -> Result<()> {
        self.lock()
            .unwrap_or_else(|e| e.into_inner())
            .get_feature(id, buf)
    }
}

/// The display's USB ids: pid.codes' open-source vendor id and the product id haptix uses.
pub const USB_VID: u16 = 0x1209;
/// See [`USB_VID`].
pub const USB_PID: u16 = 0x4854;

/// A display on USB through hidapi.
#[cfg(feature = "hid")]
pub struct HidapiTransport {
    device: hidapi::HidDevice,
}

#[cfg(feature = "hid")]
impl std::fmt::Debug for HidapiTransport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("HidapiTransport").finish_non_exhaustive()
    }
}

#[cfg(feature = "hid")]
fn hid_err(e: hidapi::HidError) -> Error {
    Error::Device {
        device: "fingertip".into(),
        message: format!("hid: {e}"),
    }
}

#[cfg(feature = "hid")]
impl HidapiTransport {
    /// The paths of the displays plugged in (USB_VID:USB_PID), with their serial numbers.
    pub fn list() -> Result<Vec<(String, String)>> {
        let api = hidapi::HidApi::new().map_err(hid_err)?;
        Ok(api
            .device_list()
            .filter(|d| d.vendor_id() == USB_VID && d.product_id() == USB_PID)
            .map(|d| {
                (
                    d.path().to_string_lossy().into_owned(),
                    d.serial_number().unwrap_or("").to_owned(),
                )
            })
            .collect())
    }

    /// Opens the display at a hidraw path.
    pub fn open(path: &str) -> Result<HidapiTransport> {
        let api = hidapi::HidApi::new().map_err(hid_err)?;
        let c =
            std::ffi::CString::new(path).map_err(|_| Error::invalid("hid path contains NUL"))?;
        let device = api.open_path(&c).map_err(hid_err)?;
        device.set_blocking_mode(false).map_err(hid_err)?;
        Ok(HidapiTransport { device })
    }
}

#[cfg(feature = "hid")]
impl HidTransport for HidapiTransport {
    fn write(&mut self, report: &[u8; REPORT_LEN]) -> Result<()> {
        self.device.write(report).map(|_| ()).map_err(hid_err)
    }

    fn read(&mut self, buf: &mut [u8; REPORT_LEN]) -> Result<bool> {
        // Drain to the newest report: a late host must not act on a stale state.
        let mut got = false;
        let mut tmp = [0u8; REPORT_LEN];
        while self.device.read_timeout(&mut tmp, 0).map_err(hid_err)? == REPORT_LEN {
            *buf = tmp;
            got = true;
        }
        Ok(got)
    }

    fn get_feature(&mut self, id: u8, buf: &mut [u8; REPORT_LEN]) -> Result<()> {
        buf[0] = id;
        let n = self.device.get_feature_report(buf).map_err(hid_err)?;
        if n != REPORT_LEN {
            return Err(Error::Device {
                device: "fingertip".into(),
                message: format!("feature report {id}: {n} bytes, expected {REPORT_LEN}"),
            });
        }
        Ok(())
    }
}
